"""The orchestration of a run: protocol -> schedule -> stimuli -> preflight -> storage -> runner.

Used by ``vibrotex run`` and ``vibrotex demo``. :func:`run_protocol` is a short sequence of
named steps:

1. :func:`_prepare`: load and check the protocol, check the dataset against ``--resume``
   (before anything is encoded or opened), build the schedule, prepare (encode or load from the
   cache) the stimuli, and build the :class:`~experiment.session.plan.SessionPlan`;
2. :func:`_require_device_check`: the latency check of ``vibrotex device check`` (unless
   ``--no-device-check``);
3. :func:`~experiment.session.preflight.open_checked`: open the display and record its handshake;
4. :func:`_run_on_display`: choose who answers, upload the stimuli (the end of the preflight),
   open the session files (new, or resumed after checking the rows on disk), run the
   :class:`~experiment.session.runner.SessionRunner` and record the end.

Before any of that, :func:`_require_terminal` refuses a keyboard session whose standard input
is not a terminal, and :func:`_open_storage` refuses a resume that cannot be done exactly
(another trial format, another responder without ``--allow-mixed-responders``, another process
holding the session) and a participant id that differs from an existing one only in case.

Whatever happens after the display is open, the responses, the display and the session files are
closed (:class:`_Held`). A failed preflight writes no session file. Every process that writes to
a session (the start and each resume) is listed in its metadata (``processes``) with who
answered (``responder``).
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import Any, TextIO

from experiment import CODEC_VERSION, __version__, schemas
from experiment.errors import VibrotexError
from experiment.protocol.model import Protocol, load_protocol, protocol_task
from experiment.session import stimuli as st
from experiment.session.curves import observer_params, session_curves
from experiment.session.observer import Observer
from experiment.session.plan import (
    DEFAULT_INSTRUCTIONS,
    FREE_INSTRUCTIONS,
    Check,
    RatingPoint,
    SessionPlan,
    SessionResult,
)
from experiment.session.preflight import (
    DRY_RUN_HINT,
    device_check,
    device_mismatch,
    handshake_check,
    open_checked,
    reconnect_checked,
)
from experiment.session.provenance import (
    changed_protocol,
    changed_provenance,
    changed_settings,
    check_resume_rows,
    check_rows_on_disk,
    condition_catalogue,
    protocol_url,
    texture_provenance,
)
from experiment.session.records import TRIAL_FORMAT_VERSION, parse_row, session_responder
from experiment.session.responses import KeyboardResponses, Prompt, Responses, SimulatedResponses
from experiment.session.runner import SessionRunner
from experiment.session.schedule import build_schedule, with_sizes
from experiment.session.storage import SessionWriter, Storage, dataset_description, utc_now

__all__ = [
    "RunOptions",
    "run_protocol",
    "build_plan",
    "session_metadata",
    "package_versions",
]

#: How long the simulated participant feels each texture in free exploration, in seconds
#: at ``--time-scale 1`` (our choice; scaled with the presentation times).
EXPLORE_DWELL_S = 1.0


@dataclass
class RunOptions:
    """What ``vibrotex run`` was asked to do."""

    protocol: str
    participant: str
    session: int = 1
    device: str | None = None
    responses: str = "keyboard"  # keyboard | simulated
    data_dir: str = "vibrotex-data"
    resume: bool = False
    time_scale: float = 1.0
    cache_dir: str | None = None
    observer_seed: int | None = None
    device_check: bool = True
    max_reconnects: int | None = None
    script: dict[tuple[int, str], list[str]] | None = None
    on_prompt: Callable[[Prompt], None] | None = None
    verbose: bool = True
    on_trial: Callable[[int, int], None] | None = None
    allow_mixed_responders: bool = False
    observer_curve: str | None = None
    allow_paths: tuple[str, ...] = ()


def build_plan(
    protocol: Protocol, trials: Sequence[Mapping[str, Any]], session: int
) -> SessionPlan:
    """A :class:`SessionPlan` from a validated protocol and its planned trial records."""
    pres = protocol.presentation
    points = tuple(
        RatingPoint(int(p["value"]), str(p["label"]), str(p["key"])) for p in protocol.rating_points
    )
    first = trials[0] if trials else {"study": protocol.study, "subject": "?"}
    rating = protocol.data.get("rating", {})
    return SessionPlan(
        study=str(first["study"]),
        subject=str(first["subject"]),
        session=session,
        trials=tuple(trials),
        mode=str(pres.get("mode", "sequential")),
        stimulus_s=float(pres.get("stimulus_s", 2.0)),
        isi_s=float(pres.get("isi_s", 0.5)),
        iti_s=float(pres.get("iti_s", 1.0)),
        time_limit_s=pres.get("time_limit_s"),
        response_timeout_s=pres.get("response_timeout_s"),
        expected_response_s=float(pres.get("expected_response_s", 2.0)),
        break_s=float(protocol.design.get("break_s", 30.0)),
        points=points,
        prompt=str(rating.get("prompt", SessionPlan.prompt)),
        instructions=str(
            rating.get("instructions")
            or (FREE_INSTRUCTIONS if pres.get("mode") == "free" else DEFAULT_INSTRUCTIONS)
        ),
        speed_mm_s=float(protocol.display.get("velocity_mm_s", 50.0)),
    )


def package_versions() -> dict[str, str]:
    """Versions of vibrotex, Python and the packages that shape the stimuli and records."""
    out = {"python": platform.python_version()}
    for name in (
        "vibrotex",
        "numpy",
        "scipy",
        "pyserial",
        "PyYAML",
        "jsonschema",
        "bitarray",
        "pandas",
        "statsmodels",
    ):
        try:
            out[name] = version(name)
        except PackageNotFoundError:  # pragma: no cover
            out[name] = "not installed"
    return out


def session_metadata(
    protocol: Any, opts: RunOptions, prepared: Mapping[str, Any], n_trials: int, url: str
) -> dict[str, Any]:
    """Provenance of a session (``data_schema/session.schema.json``)."""
    textures = texture_provenance(protocol)
    stim = {
        sid: {"texture": s.texture_id, "params": s.params, "stats": s.stats}
        for sid, s in prepared.items()
    }
    meta: dict[str, Any] = {
        "format": "vibrotex-session/1",
        "study": protocol.study,
        "subject": opts.participant,
        "session": opts.session,
        "protocol": {
            "file": str(opts.protocol),
            "sha256": protocol.sha256,
            "study_version": str(protocol.data["study"].get("version", "")),
            "data": protocol.data,
        },
        "textures": textures,
        "conditions": condition_catalogue(protocol),
        "stimuli": stim,
        "codec_version": CODEC_VERSION,
        "versions": package_versions(),
        "device": {"url": url, "handshake": None},
        "seed": protocol.seed,
        "start_utc": utc_now(),
        "end_utc": None,
        "status": "running",
        "n_trials": n_trials,
        "analysis": dict(protocol.analysis),
        "responses": {"kind": opts.responses},
        "time_scale": opts.time_scale,
        "trial_format": TRIAL_FORMAT_VERSION,
        "processes": [],
        "resumes": [],
    }
    observer = observer_record(protocol, opts)
    if observer is not None:
        meta["responses"]["observer"] = observer
    meta["curves"] = session_curves(protocol, opts)
    return meta


def observer_record(protocol: Any, opts: RunOptions) -> dict[str, Any] | None:
    """The simulated participant of a rating session as its metadata records it (model,
    seed, parameters), or None when a person answers."""
    if opts.responses != "simulated":
        return None
    return {
        "model": "experiment.session.observer (supra-threshold spectral Weber model)",
        "seed": protocol.seed if opts.observer_seed is None else opts.observer_seed,
        "params": asdict(observer_params(opts)),
    }


def process_entry(role: str, responder: str, **settings: Any) -> dict[str, Any]:
    """One process that wrote to a session: ``role`` (``start`` or ``resume``), when, which
    process on which host, which vibrotex, and who answered (``responder``), with the
    ``settings`` it ran with (:func:`run_settings`: device, time scale, simulated
    participant)."""
    return {
        "role": role,
        "t": utc_now(),
        "pid": os.getpid(),
        "host": platform.node(),
        "vibrotex": __version__,
        "responder": responder,
        **settings,
    }


def run_settings(url: str, time_scale: float, observer: Mapping[str, Any] | None) -> dict:
    """What one process of a session ran with, for its ``processes`` and ``resumes``
    entries: the display's URL, the time scale and, for a simulated participant, its record
    (a resume may use another device; the other two must be the session's,
    :func:`~experiment.session.provenance.changed_settings`)."""
    out: dict[str, Any] = {"device": url, "time_scale": time_scale}
    if observer is not None:
        out["observer"] = dict(observer)
    return out


def _json_safe(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=str))


# --------------------------------------------------------------------------- run_protocol


@dataclass
class _Ready:
    """What the offline part of the preflight made ready; no device is touched yet."""

    protocol: Protocol
    storage: Storage
    prepared: dict[str, st.Stimulus]
    records: list[dict[str, Any]]
    plan: SessionPlan
    url: str
    checks: list[Check]


@dataclass
class _Held:
    """What a run has opened and closes whatever happens: responses, display, session files."""

    display: Any
    responses: Responses | None = None
    runner: SessionRunner | None = None
    writer: SessionWriter | None = None

    def close(self) -> None:
        """Close the responses, then the display (the runner's, which a reconnect may have
        replaced), then the session files; only the last may raise."""
        if self.responses is not None:
            try:
                self.responses.close()
            except Exception:  # noqa: BLE001
                pass
        self._close_display()
        if self.writer is not None:
            self.writer.close()

    def _close_display(self) -> None:
        if self.runner is not None:
            try:
                self.runner.display.close()
                return
            except Exception:  # noqa: BLE001 - fall back to the display first opened
                pass
        try:
            self.display.close()
        except Exception:  # noqa: BLE001
            pass


def _say(out: TextIO, text: str) -> None:
    """A line for the experimenter; nothing if the screen is gone (a closed terminal gives
    EIO): the session's files, not the screen, hold what happened."""
    try:
        out.write(text + "\n")
        out.flush()
    except OSError:
        pass


def run_protocol(opts: RunOptions, *, out: TextIO | None = None) -> SessionResult:
    """Preflight, then run (or resume) one session of a protocol. See ``vibrotex run``.

    The steps are listed in the module docstring.
    """
    out = out or sys.stdout
    _require_terminal(opts)
    if protocol_task(opts.protocol) == "threshold":  # a detection task: its own session
        from experiment.session.threshold_run import run_threshold_protocol

        return run_threshold_protocol(opts, out=out)
    ready = _prepare(opts)
    if opts.device_check:
        _require_device_check(ready, out)
    display, caps = open_checked(ready.url)
    problem = device_mismatch(caps, float(ready.protocol.display["refresh_hz"]))
    if problem:  # before any file is written
        display.close()
        raise VibrotexError(f"preflight failed: handshake: {problem}")
    ready.checks.append(handshake_check(caps))
    held = _Held(display)
    try:
        return _run_on_display(opts, ready, held, caps, out)
    finally:
        held.close()


def _stdin_is_terminal() -> bool:
    try:
        return os.isatty(sys.stdin.fileno())
    except (AttributeError, OSError, ValueError):  # closed, replaced or not a real file
        return False


def _require_terminal(opts: RunOptions) -> None:
    """A keyboard session needs a terminal: refuse before any file is created."""
    if opts.responses == "keyboard" and not _stdin_is_terminal():
        raise VibrotexError(
            "--responses keyboard needs a terminal, and standard input is not one: run "
            "vibrotex run in a terminal (or tmux/ssh), or use --responses simulated for a dry run"
        )


def _prepare(opts: RunOptions) -> _Ready:
    """Protocol, dataset state, schedule, stimuli and plan, with their preflight checks."""
    # raises with every problem, FILE:LINE:COL; files only inside the protocol's folder
    proto = load_protocol(opts.protocol, allow=opts.allow_paths)
    checks = [
        Check(
            "protocol",
            True,
            f"{opts.protocol}: valid; study {proto.study!r} "
            f"v{proto.data['study'].get('version', '?')}, {len(proto.conditions)} "
            f"conditions, sha256 {proto.sha256[:12]}",
        )
    ]
    storage = _open_storage(proto, opts)
    trials = build_schedule(proto, opts.participant, opts.session)
    prepared = st.prepare(proto, st.used_conditions(trials), opts.cache_dir)
    checks.append(_stimuli_check(prepared, opts.cache_dir))
    trials = with_sizes(trials, st.sizes(prepared))
    records = [t.record() for t in trials]
    checks.append(
        Check(
            "schedule",
            True,
            f"{len(records)} trials for participant "
            f"{opts.participant}, session {opts.session} (seed {proto.seed})",
        )
    )
    plan = build_plan(proto, records, opts.session)
    if opts.resume:  # before the device: a resume refused later would have repaired files
        check_rows_on_disk(storage, (proto.study, opts.participant, opts.session), parse_row, plan)
    url = opts.device or protocol_url(proto, opts.data_dir)
    return _Ready(proto, storage, prepared, records, plan, url, checks)


def _open_storage(proto: Protocol, opts: RunOptions) -> Storage:
    """The dataset, checked against ``--resume`` before anything is encoded or opened."""
    storage = Storage(opts.data_dir)
    key = (proto.study, opts.participant, opts.session)
    state = storage.status(*key)
    if not opts.resume:
        storage.ensure_new(
            *key
        )  # raises (also for an id that differs only in case), or clears a stub
        return storage
    if state == "absent":
        other = storage.participant_clash(opts.participant)
        hint = f" (participant {other} exists: ids differ only in case?)" if other else ""
        raise VibrotexError(
            f"session {opts.session} of participant {opts.participant} does not exist in "
            f"{opts.data_dir}{hint}; run without --resume to start it"
        )
    if state == "complete":
        storage.open_for_resume(*key)  # raises
    storage.ensure_idle(*key)  # before the device
    storage.ensure_current_format(*key)
    meta = storage.read_metadata(*key) or {}
    refuse_changed(storage, proto, meta, opts, observer_record(proto, opts))
    return storage


def refuse_changed(
    storage: Storage,
    proto: Any,
    meta: Mapping[str, Any],
    opts: RunOptions,
    observer: Mapping[str, Any] | None,
) -> None:
    """Refuse a resume (before the device) of a session that another responder answered, or
    whose protocol file, textures or curves changed, or that would run with other settings
    (``observer``: this process's simulated participant, as its metadata records it)."""
    _check_responder(meta, opts)
    changed = changed_protocol(proto, meta) or changed_provenance(proto, meta)
    if changed:
        nxt = storage.next_free_session(proto.study, opts.participant)
        raise VibrotexError(
            f"{changed}; the session cannot be resumed exactly; restore it, or start a new "
            f"session with --session {nxt}"
        )
    other = changed_settings(meta, opts.time_scale, observer)
    if other:  # says which flag to give
        raise VibrotexError(f"session {opts.session} of participant {opts.participant}: {other}")


def _check_responder(meta: Mapping[str, Any], opts: RunOptions) -> None:
    """Refuse a resume by another responder than the session's (unless mixing is allowed)."""
    was = session_responder(meta)
    if was is None or was == opts.responses or opts.allow_mixed_responders:
        return
    raise VibrotexError(
        f"session {opts.session} of participant {opts.participant} is answered by {was}; "
        f"resuming it with --responses {opts.responses} would mix {was} and {opts.responses} "
        f"answers in one session. Resume with --responses {was}, or pass "
        "--allow-mixed-responders to record a mixed session"
    )


def _stimuli_check(prepared: Mapping[str, st.Stimulus], cache: str | None) -> Check:
    computed = sum(1 for s in prepared.values() if s.computed)
    where = cache or st.default_cache_dir()
    return Check(
        "stimuli",
        True,
        f"{len(prepared)} stimuli ready ({computed} encoded, "
        f"{len(prepared) - computed} from the cache in {where})",
    )


def _require_device_check(ready: _Ready, out: TextIO) -> None:
    """Run the device check; on failure print the preflight so far and refuse to go on."""
    chk = device_check(ready.url, ready.protocol.display)
    ready.checks.append(chk)
    if not chk.ok:
        for c in ready.checks:
            _say(out, c.line())
        raise VibrotexError(f"preflight failed: {chk.name}: {chk.found}; {DRY_RUN_HINT}")


def _run_on_display(
    opts: RunOptions, ready: _Ready, held: _Held, caps: dict[str, Any], out: TextIO
) -> SessionResult:
    """Upload, open the session files, run, and record the end (the display is open)."""
    held.responses = _make_responses(opts, ready.protocol)
    runner = held.runner = _make_runner(opts, ready, held, caps, out)
    _finish_preflight(runner, ready, opts, out)
    ready.storage.ensure_dataset(dataset_description(ready.protocol.study))
    if opts.resume:
        writer, rows, notes = _reopen_session(opts, ready, held)
    else:
        writer, rows, notes = _create_session(opts, ready, held)
    runner.writer = writer
    preflight = [{"name": c.name, "ok": c.ok, "found": c.found} for c in ready.checks]
    if opts.resume and (rows or _start_recorded(writer.metadata)):
        settings = run_settings(ready.url, opts.time_scale, observer_record(ready.protocol, opts))
        _record_resume(writer, rows, notes, preflight, caps, runner.responder, out, settings)
    else:  # a new session, or one whose creation stopped (a full disk) before its start
        # was recorded and before any trial: this process is its start
        _record_start(writer, opts, ready, preflight, caps, runner.responder)
    result = runner.run(rows)
    _record_end(writer, result)
    _say(out, f"data: {writer.paths.data}")
    return result


def _make_responses(opts: RunOptions, proto: Protocol) -> Responses:
    """Who answers: this terminal's keyboard, or the simulated participant."""
    if opts.responses == "simulated":
        seed = proto.seed if opts.observer_seed is None else opts.observer_seed
        obs = Observer(opts.participant, seed=seed, params=observer_params(opts))

        def rate(t: Mapping[str, Any], s: tuple[Any, Any]) -> tuple[int, float]:
            return obs.rate(*s, trial=int(t["trial"]), key=(t["stimulus_a"], t["stimulus_b"]))

        return SimulatedResponses(
            rate=rate,
            script=dict(opts.script or {}),
            on_prompt=opts.on_prompt,
            explore_s=EXPLORE_DWELL_S * opts.time_scale,
        )
    if opts.responses == "keyboard":
        return KeyboardResponses()
    raise VibrotexError(f"--responses must be keyboard or simulated, not {opts.responses!r}")


def _make_runner(
    opts: RunOptions, ready: _Ready, held: _Held, caps: dict[str, Any], out: TextIO
) -> SessionRunner:
    """The runner, without a writer: it is attached after the upload, so that a failed
    preflight writes no session file."""

    def connect() -> Any:
        return reconnect_checked(ready.url, caps)

    assert held.responses is not None
    responder = str(getattr(held.responses, "kind", "scripted"))
    runner = SessionRunner(
        ready.plan,
        ready.prepared,
        held.display,
        connect,
        held.responses,
        None,  # type: ignore[arg-type]
        out=out,
        time_scale=opts.time_scale,
        capabilities=caps,
        max_reconnects=opts.max_reconnects,
        verbose=opts.verbose,
        responder=responder,
    )
    runner.on_trial = opts.on_trial
    return runner


def _finish_preflight(runner: SessionRunner, ready: _Ready, opts: RunOptions, out: TextIO) -> None:
    """Upload the stimuli (the last check), print the preflight, refuse to go on if it failed."""
    ready.checks.append(runner.upload_all())
    if opts.verbose:
        _say(out, "preflight:")
        for c in ready.checks:
            _say(out, c.line())
    if not ready.checks[-1].ok:
        raise VibrotexError(f"preflight failed: {ready.checks[-1].found}")


def _reopen_session(
    opts: RunOptions, ready: _Ready, held: _Held
) -> tuple[SessionWriter, list[dict[str, str]], list[str]]:
    """Reopen an incomplete session whose rows on disk and protocol match this schedule."""
    storage, proto = ready.storage, ready.protocol
    writer, rows, notes = storage.open_for_resume(proto.study, opts.participant, opts.session)
    held.writer = writer
    nxt = storage.next_free_session(proto.study, opts.participant)
    check_resume_rows(rows, ready.plan, nxt)  # checked before the device too (_prepare)
    return writer, rows, notes


def _create_session(
    opts: RunOptions, ready: _Ready, held: _Held
) -> tuple[SessionWriter, list[dict[str, str]], list[str]]:
    """Create the session files with the provenance metadata; no rows, no repairs."""
    proto = ready.protocol
    meta = session_metadata(proto, opts, ready.prepared, len(ready.records), ready.url)
    problems = schemas.errors(_json_safe(meta), "session")
    if problems:  # pragma: no cover - a bug, not a user error
        raise VibrotexError(f"session metadata does not fit the schema: {problems[0]}")
    writer = ready.storage.create_session(proto.study, opts.participant, opts.session, meta)
    held.writer = writer
    return writer, [], []


def _record_resume(
    writer: SessionWriter,
    rows: Sequence[Mapping[str, Any]],
    notes: Sequence[str],
    preflight: list[dict[str, Any]],
    caps: Mapping[str, Any],
    responder: str,
    out: TextIO,
    settings: Mapping[str, Any],
) -> None:
    """Metadata and journal of a resume: rows on disk, repairs made, the new preflight, and
    the process with its responder and ``settings`` (:func:`run_settings`; a mixed session
    is marked and journalled)."""
    meta = writer.metadata
    resumes = list(meta.get("resumes", []))
    resumes.append(
        {
            "t": utc_now(),
            "rows_on_disk": len(rows),
            "repairs": list(notes),
            "preflight": preflight,
            "responder": responder,
            **settings,
        }
    )
    processes = [*(meta.get("processes") or []), process_entry("resume", responder, **settings)]
    was = session_responder(meta)
    responses = dict(meta.get("responses") or {})
    if was is not None and was != responder:
        kinds = sorted({*responses.get("responders", [was]), responder})
        responses.update(mixed=True, responders=kinds)
        writer.journal("mixed_responders", session_responder=was, responder=responder)
        _say(out, f"note: this session now mixes answers by {' and '.join(kinds)}")
    writer.write_metadata(
        status="running", resumes=resumes, processes=processes, responses=responses, end_utc=None
    )
    for n in notes:
        writer.journal("repair", note=n)
        _say(out, f"repaired: {n}")
    writer.journal(
        "resume", rows_on_disk=len(rows), handshake=caps, responder=responder, **settings
    )


def _start_recorded(meta: Mapping[str, Any]) -> bool:
    """True if the session metadata lists the process that started the session."""
    procs = meta.get("processes")
    return isinstance(procs, list) and any(
        isinstance(p, dict) and p.get("role") == "start" for p in procs
    )


def _record_start(
    writer: SessionWriter,
    opts: RunOptions,
    ready: _Ready,
    preflight: list[dict[str, Any]],
    caps: Mapping[str, Any],
    responder: str,
) -> None:
    writer.write_metadata(
        device={"url": ready.url, "handshake": caps},
        preflight=preflight,
        processes=[
            process_entry(
                "start",
                responder,
                **run_settings(ready.url, opts.time_scale, observer_record(ready.protocol, opts)),
            )
        ],
    )
    writer.journal(
        "session_start",
        participant=opts.participant,
        session=opts.session,
        n_trials=len(ready.records),
        device=ready.url,
        handshake=caps,
        responder=responder,
    )


def _record_end(writer: SessionWriter, result: SessionResult) -> None:
    writer.journal(
        "session_end",
        status=result.status,
        completed=result.completed,
        skipped=result.skipped,
        timeouts=result.timeouts,
        faults=result.faults,
    )
    writer.write_metadata(
        status=result.status,
        end_utc=utc_now(),
        result={
            "completed": result.completed,
            "skipped": result.skipped,
            "timeouts": result.timeouts,
            "faults": result.faults,
            "undos": result.undos,
            "uploads": result.uploads,
        },
    )
