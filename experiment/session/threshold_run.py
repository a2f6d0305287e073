"""One threshold session, preflight to end: what ``vibrotex run`` does with ``task: threshold``.

:func:`run_threshold_protocol` follows the rating session's steps
(:mod:`experiment.session.orchestrate`):

1. load the protocol, check the dataset against ``--resume``, plan the trials
   (:func:`~experiment.session.threshold_plan.plan_trials`) and the tracks;
2. the device check (unless ``--no-device-check``);
3. open the display and **refuse one without the time-signal mode** (wire-protocol extension 1)
   before any file is written; check every frequency against its signal rate;
4. who answers: the keyboard, or the simulated detector
   (:class:`~experiment.psychophysics.observer.DetectionObserver`) around ``--observer-curve``
   (the prior curve when it is not given);
5. create the session files (or reopen them after checking the rows on disk), run the
   :class:`~experiment.session.threshold_task.ThresholdRunner`, record the end.

The files are ``DIR/data/study-<study>_subject-<id>_session-<n>_task-threshold_*``
(:data:`THRESHOLD_ROWS`); the metadata (``data_schema/session.schema.json``, ``task:
threshold``) records the tracks, the calibration, the contactor, the handshake, and the
SHA-256 of every curve used (the prior, the observer's).
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from typing import Any, TextIO

from experiment import CODEC_VERSION, schemas
from experiment.display.base import signal_rate_hz
from experiment.errors import VibrotexError
from experiment.protocol.model import load_protocol
from experiment.protocol.threshold import ThresholdProtocol, contactor_area_cm2
from experiment.psychophysics.observer import DetectionObserver, DetectionParams
from experiment.session.curves import curve_entry
from experiment.session.orchestrate import (
    RunOptions,
    _json_safe,
    _record_resume,
    package_versions,
    process_entry,
    refuse_changed,
    run_settings,
)
from experiment.session.plan import Check, SessionResult
from experiment.session.preflight import (
    DRY_RUN_HINT,
    device_check,
    handshake_check,
    open_checked,
    reconnect_checked,
)
from experiment.session.provenance import check_rows_on_disk, protocol_url
from experiment.session.responses import KeyboardResponses, Responses
from experiment.session.storage import RowFormat, Storage, dataset_description, utc_now
from experiment.session.threshold_plan import plan_trials, track_specs
from experiment.session.threshold_records import (
    THRESHOLD_COLUMNS,
    THRESHOLD_TASK,
    format_threshold_row,
    parse_threshold_row,
)
from experiment.session.threshold_task import DetectionResponses, ThresholdRunner

__all__ = ["THRESHOLD_ROWS", "run_threshold_protocol", "threshold_metadata"]

#: The rows of a threshold session and the ``task-threshold`` keyword of its files.
THRESHOLD_ROWS = RowFormat(THRESHOLD_COLUMNS, format_threshold_row, task=THRESHOLD_TASK)


def _say(out: TextIO, text: str) -> None:
    out.write(text + "\n")
    out.flush()


def _observer_curve(opts: RunOptions, proto: ThresholdProtocol) -> str:
    return str(opts.observer_curve) if opts.observer_curve else proto.prior_curve


def threshold_metadata(
    proto: ThresholdProtocol, opts: RunOptions, specs: dict[float, Any], n_trials: int, url: str
) -> dict[str, Any]:
    """Provenance of a threshold session (``data_schema/session.schema.json``)."""
    disp = proto.display
    curves = [curve_entry("prior", proto.prior_curve)]
    meta: dict[str, Any] = {
        "format": "vibrotex-session/1",
        "task": "threshold",
        "study": proto.study,
        "subject": opts.participant,
        "session": opts.session,
        "protocol": {
            "file": str(opts.protocol),
            "sha256": proto.sha256,
            "study_version": str(proto.data["study"].get("version", "")),
            "data": proto.data,
        },
        "codec_version": CODEC_VERSION,
        "versions": package_versions(),
        "device": {"url": url, "handshake": None},
        "seed": proto.seed,
        "start_utc": utc_now(),
        "end_utc": None,
        "status": "running",
        "n_trials": n_trials,
        "threshold": {
            "paradigm": proto.paradigm,
            "method": proto.method,
            "tracks": [s.as_dict() for s in specs.values()],
            "stimulus": dict(proto.stimulus),
            "calibration": dict(disp["calibration"]),
            "contactor": {
                "diameter_mm": float(disp["contactor_diameter_mm"]),
                "area_cm2": contactor_area_cm2(disp["contactor_diameter_mm"]),
            },
        },
        "responses": {"kind": opts.responses},
        "time_scale": opts.time_scale,
        "resumes": [],
    }
    observer = threshold_observer(proto, opts)
    if observer is not None:
        curves.append(curve_entry("observer", observer["curve"]))
        meta["responses"]["observer"] = observer
    meta["curves"] = curves
    return meta


def threshold_observer(proto: ThresholdProtocol, opts: RunOptions) -> dict[str, Any] | None:
    """The simulated detector of a threshold session as its metadata records it (model,
    seed, curve, parameters), or None when a person answers."""
    if opts.responses != "simulated":
        return None
    return {
        "model": "experiment.psychophysics.observer (psychometric detector around a curve)",
        "seed": proto.seed if opts.observer_seed is None else opts.observer_seed,
        "curve": _observer_curve(opts, proto),
        "params": DetectionParams().as_dict(),
    }


def _storage(proto: ThresholdProtocol, opts: RunOptions) -> Storage:
    """The dataset of threshold rows, checked against ``--resume`` before the display."""
    storage = Storage(opts.data_dir, rows=THRESHOLD_ROWS)
    key = (proto.study, opts.participant, opts.session)
    state = storage.status(*key)
    if not opts.resume:
        if state != "absent":
            storage.ensure_new(*key)
        return storage
    if state == "absent":
        raise VibrotexError(
            f"session {opts.session} of participant {opts.participant} does not exist in "
            f"{opts.data_dir}; run without --resume to start it"
        )
    if state == "complete":
        storage.open_for_resume(*key)  # raises
    storage.ensure_idle(*key)
    refuse_changed(
        storage, proto, storage.read_metadata(*key) or {}, opts, threshold_observer(proto, opts)
    )
    check_rows_on_disk(storage, key, parse_threshold_row)  # the rows the tracks will be fed
    return storage


def _signal_check(caps: dict[str, Any], url: str, proto: ThresholdProtocol) -> tuple[int, Check]:
    """The display's signal rate; a display without the time-signal mode is refused."""
    rate = signal_rate_hz(caps)
    if rate is None:
        raise VibrotexError(
            f"display {url} ({caps.get('name', '?')}) has no time-signal mode (wire-protocol "
            "extension 1, docs/wire-protocol.md section 8); threshold protocols need it: update "
            "the device's firmware, or use the emulator (loop://, vibrotex emulator)"
        )
    too_high = [f for f in proto.frequencies if not f < rate / 2]
    if too_high:
        raise VibrotexError(
            f"display {url} plays signals at {rate} Hz: {', '.join(f'{f:g}' for f in too_high)} "
            f"Hz are at or above its Nyquist limit {rate / 2:g} Hz"
        )
    samples = int(round(float(proto.stimulus["duration_s"]) * rate))
    max_table = caps.get("max_table")
    if isinstance(max_table, int) and samples > max_table:
        raise VibrotexError(
            f"display {url} holds tables of at most {max_table} samples: a burst of "
            f"{float(proto.stimulus['duration_s']):g} s at {rate} Hz has {samples}; shorten "
            "stimulus.duration_s"
        )
    return rate, Check(
        "time signal", True, f"{rate} Hz signal rate (extension 1), bursts of {samples} samples"
    )


def _responses(opts: RunOptions, proto: ThresholdProtocol) -> tuple[Responses, str]:
    if opts.responses == "simulated":
        from experiment.codec.threshold import load_curve

        curve = load_curve(_observer_curve(opts, proto))
        seed = proto.seed if opts.observer_seed is None else opts.observer_seed
        obs = DetectionObserver(opts.participant, seed, lambda f: float(curve.at(f)))
        return DetectionResponses(obs, proto.paradigm, on_prompt=opts.on_prompt), "simulated"
    if opts.responses == "keyboard":
        return KeyboardResponses(), "keyboard"
    raise VibrotexError(f"--responses must be keyboard or simulated, not {opts.responses!r}")


def run_threshold_protocol(opts: RunOptions, *, out: TextIO | None = None) -> SessionResult:
    """Preflight, then run (or resume) one threshold session. See the module docstring."""
    out = out or sys.stdout
    proto = load_protocol(opts.protocol)
    if not isinstance(proto, ThresholdProtocol):  # pragma: no cover - dispatched by task
        raise VibrotexError(f"{opts.protocol} is not a threshold protocol")
    checks = [
        Check(
            "protocol",
            True,
            f"{opts.protocol}: valid threshold task; study {proto.study!r}, "
            f"{len(proto.frequencies)} frequencies, {proto.paradigm} {proto.method}, "
            f"sha256 {proto.sha256[:12]}",
        )
    ]
    storage = _storage(proto, opts)
    trials = plan_trials(proto, opts.participant, opts.session)
    specs = track_specs(proto)
    checks.append(Check("plan", True, f"up to {len(trials)} trials (seed {proto.seed})"))
    url = opts.device or protocol_url(proto, opts.data_dir)  # confined, as a rating study's
    if opts.device_check:
        chk = device_check(url, proto.display)
        checks.append(chk)
        if not chk.ok:
            for c in checks:
                _say(out, c.line())
            raise VibrotexError(f"preflight failed: {chk.name}: {chk.found}; {DRY_RUN_HINT}")
    display, caps = open_checked(url)
    writer = None
    responses: Responses | None = None
    runner: ThresholdRunner | None = None
    try:
        rate, chk = _signal_check(caps, url, proto)
        checks += [handshake_check(caps), chk]
        responses, responder = _responses(opts, proto)
        if opts.verbose:
            _say(out, "preflight:")
            for c in checks:
                _say(out, c.line())
        desc = dataset_description(proto.study)
        desc["variableMeasured"] = list(THRESHOLD_COLUMNS)
        storage.ensure_dataset(desc)
        preflight = [{"name": c.name, "ok": c.ok, "found": c.found} for c in checks]
        if opts.resume:
            writer, rows, notes = storage.open_for_resume(
                proto.study, opts.participant, opts.session
            )
            settings = run_settings(url, opts.time_scale, threshold_observer(proto, opts))
            _record_resume(writer, rows, notes, preflight, caps, responder, out, settings)
        else:
            meta = threshold_metadata(proto, opts, specs, len(trials), url)
            problems = schemas.errors(_json_safe(meta), "session")
            if problems:  # pragma: no cover - a bug, not a user error
                raise VibrotexError(f"session metadata does not fit the schema: {problems[0]}")
            writer = storage.create_session(proto.study, opts.participant, opts.session, meta)
            rows = []
            writer.write_metadata(
                device={"url": url, "handshake": caps},
                preflight=preflight,
                processes=[
                    process_entry(
                        "start",
                        responder,
                        **run_settings(url, opts.time_scale, threshold_observer(proto, opts)),
                    )
                ],
            )
            writer.journal(
                "session_start",
                participant=opts.participant,
                session=opts.session,
                n_trials=len(trials),
                device=url,
                handshake=caps,
                responder=responder,
            )

        def connect() -> Any:
            return reconnect_checked(url, caps)

        runner = ThresholdRunner(
            proto,
            trials,
            specs,
            display,
            connect,
            responses,
            writer,
            responder=responder,
            signal_rate_hz=rate,
            out=out,
            time_scale=opts.time_scale,
            max_reconnects=opts.max_reconnects,
            verbose=opts.verbose,
        )
        runner.on_trial = opts.on_trial
        result = runner.run(rows)
        writer.journal(
            "session_end",
            status=result.status,
            completed=result.completed,
            skipped=result.skipped,
            faults=result.faults,
        )
        writer.write_metadata(
            status=result.status,
            end_utc=utc_now(),
            result={k: v for k, v in asdict(result).items() if k != "uploads"},
        )
        _say(out, f"data: {writer.paths.data}")
        return result
    finally:
        if responses is not None:
            try:
                responses.close()
            except Exception:  # noqa: BLE001
                pass
        try:
            (runner.display if runner is not None else display).close()
        except Exception:  # noqa: BLE001
            pass
        if writer is not None:
            writer.close()
