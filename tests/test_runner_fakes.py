"""Fakes shared by the session tests: an in-memory display and a small hand-made plan."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiment.codec.textures import Texture
from experiment.display.serial_link import DeviceDisconnected

DEMO = Path(__file__).resolve().parent.parent / "protocols" / "demo.yaml"


def run_options(tmp_path: Path, **kw: Any) -> Any:
    """``RunOptions`` of a quick simulated session of the demo protocol on the in-process
    emulator (participant R01, time scale 0.02, no device check), its dataset and stimulus
    cache under ``tmp_path``; ``kw`` overrides any field."""
    from experiment.session.orchestrate import RunOptions

    base = dict(
        protocol=str(DEMO),
        participant="R01",
        device="loop://",
        responses="simulated",
        data_dir=str(tmp_path / "ds"),
        time_scale=0.02,
        cache_dir=str(tmp_path / "cache"),
        device_check=False,
        verbose=False,
    )
    return RunOptions(**{**base, **kw})


def device_error_type() -> type[Exception]:
    """The error a display raises when its link is gone (what the runner must survive)."""
    return DeviceDisconnected


class FakeDisplay:
    """Records every call; ``fail_at`` raises a device error at the n-th ``play``."""

    def __init__(self, log: list, *, fail_at: int | None = None, slots: int = 8) -> None:
        self.log = log
        self.fail_at = fail_at
        self.plays = 0
        self.slots = slots
        self.tables: dict[int, Any] = {}
        self.selected: int | None = None
        self._state = "idle"

    def open(self) -> dict:
        self.log.append(("open",))
        return {"slots": self.slots, "protocol_version": 1}

    def upload(self, slot: int, table: Any) -> dict:
        self._check()
        self.tables[slot] = table
        self.log.append(("upload", slot))
        return {"bytes": 100, "seconds": 0.001, "retries": 0}

    def _check(self) -> None:
        if self._state.startswith("fault"):
            raise device_error_type()("device disconnected (test)")

    def select(self, slot: int) -> None:
        self._check()
        assert slot in self.tables
        self.selected = slot
        self.log.append(("select", slot))

    def play(self) -> None:
        self._check()
        self.plays += 1
        if self.fail_at is not None and self.plays == self.fail_at:
            self._state = "fault: disconnected"
            raise device_error_type()("device disconnected (test)")
        self._state = "playing"
        self.log.append(("play", self.tables[self.selected]))

    def stop(self) -> None:
        if self._state.startswith("fault"):
            raise device_error_type()("device disconnected (test)")
        self._state = "idle"
        self.log.append(("stop",))

    def heartbeat(self) -> None:
        if self._state.startswith("fault"):
            raise device_error_type()("device disconnected (test)")

    def close(self) -> None:
        self.log.append(("close",))

    @property
    def state(self) -> str:
        return self._state


@dataclass(frozen=True)
class FakeStimulus:
    table: Any
    texture: Texture


def make_stimuli(n_levels: int = 3) -> tuple[dict[str, FakeStimulus], list[str]]:
    """A reference and ``n_levels`` scaled copies (bigger scale = more different)."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=512)
    stim = {}
    ids = []
    for i in range(n_levels + 1):
        sid = f"{i:016x}"
        stim[sid] = FakeStimulus(table=f"table-{i}", texture=Texture(x * (1 + 0.5 * i), dx_um=0.5))
        ids.append(sid)
    return stim, ids


def make_trials(
    ids: list[str],
    *,
    reps: int = 2,
    practice: int = 1,
    subject: str = "P01",
    study: str = "unit-study",
    session: int = 1,
) -> list[dict]:
    """Planned trial records: controls and levels L=14,12,.. of texture 'wood'."""
    trials = []
    n = 0
    levels = [14, 12, 10, 8, 6, 4][: len(ids) - 1]
    plan = [(0, None)] * practice
    for rep in range(1, reps + 1):
        plan += [(rep, None)] + [(rep, L) for L in levels]
    rep_count: dict[str, int] = {}
    for block, L in plan:
        n += 1
        comp = ids[0] if L is None else ids[levels.index(L) + 1]
        cond = "wood/none" if L is None else f"wood/linear/L{L}"
        rep_count[cond] = rep_count.get(cond, 0) + (block != 0)
        order = "reference_first" if n % 2 else "compressed_first"
        a, b = (ids[0], comp) if order == "reference_first" else (comp, ids[0])
        trials.append(
            dict(
                study=study,
                subject=subject,
                session=session,
                trial=n,
                block=block,
                texture="wood",
                method="none" if L is None else "linear",
                levels=L,
                shift_db=None,
                data_size_ratio=1.0 if L is None else float(np.log2(L) / 16),
                pair_order=order,
                is_control=L is None,
                is_practice=block == 0,
                condition=cond,
                repetition=max(1, rep_count[cond]),
                stimulus_a=a,
                stimulus_b=b,
                quantizer=None if L is None else "paper",
            )
        )
    return trials


def fake_runner(
    plan: Any,
    stim: Any,
    responses: Any,
    writer: Any,
    display: Any = None,
    connect: Any = None,
    log: list | None = None,
) -> Any:
    """A :class:`~experiment.session.runner.SessionRunner` of ``plan`` on a
    :class:`FakeDisplay` (``display``, or a new one logging into ``log``), reconnecting with
    ``connect`` (default: fresh fakes on the same log), writing through ``writer``, quiet,
    with quick heartbeats and at most 3 reconnects."""
    import io

    from experiment.session.runner import SessionRunner

    log = [] if log is None else log
    display = display if display is not None else FakeDisplay(log)
    return SessionRunner(
        plan,
        stim,
        display,
        connect or (lambda: FakeDisplay(log)),
        responses,
        writer,
        out=io.StringIO(),
        heartbeat_s=0.01,
        capabilities=display.open(),
        max_reconnects=3,
    )


def rewrite_columns(data: Path, columns: Any) -> None:
    """Rewrite a trial CSV with only ``columns``, in their order (an older trial format)."""
    import csv
    import io

    with open(data, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    data.write_text(buf.getvalue(), encoding="utf-8")


class QueuedTelemetry:
    """What a fake display's telemetry needs to be taken: ``queued`` record arrays, handed
    over (concatenated) and forgotten by ``take_telemetry``."""

    queued: list

    def take_telemetry(self) -> Any:
        from experiment.display.messages import TELEMETRY_DTYPE

        out = np.concatenate(self.queued) if self.queued else np.zeros(0, TELEMETRY_DTYPE)
        self.queued = []
        return out


def folder_digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` and the SHA-256 of its bytes (what a refusal must leave)."""
    import hashlib

    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }
