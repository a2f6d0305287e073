"""Device check: handshake, upload and verify a test table, and measure the timing.

``vibrotex device check --device URL`` runs :func:`run_check`. It measures

* ``command_rtt_ms``: round trips of Ping requests, retries included (what a command costs
  the host);
* ``position_to_output_ms``: for each telemetry record, the device's own time from reading
  the position to the output at that position;
* ``missed_deadlines``: refreshes whose output came later than the device's deadline,
  counted by the device (StatusReport) over the measuring window;
* ``retries``: retransmissions the driver needed (drops, corruption).

Each latency figure has ``p50``, ``p99``, ``max`` and ``n`` with n >= ``samples`` (1,000 by
default, enough for a p99). The check passes when the upload verified, the position to
output p99 is under ``max_latency_ms`` (40 ms by default, the protocol's
``display.max_latency_ms``: Okamoto, Konyo, Saga & Tadokoro, IEEE ToH 2(2), 2009, found that
people notice a change of a vibrotactile texture from about 40 ms of delay; the design goal is
1 ms, three refresh periods at 3 kHz), and at most ``max_missed_fraction`` of the refreshes
measured missed their deadline (:func:`missed_verdict`; 1 % by default, the protocol's
``display.max_missed_fraction``). ``vibrotex run``'s preflight and ``vibrotex device check``
give the same verdict (:func:`verdict`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment import __version__
from experiment.display.table import DisplayTable

__all__ = [
    "CheckResult",
    "run_check",
    "summarize_ms",
    "check_table",
    "missed_verdict",
    "verdict",
    "REQUIREMENT_MS",
    "MAX_MISSED_FRACTION",
    "MAX_LATENCY_LIMIT_MS",
    "MISSED_DEADLINE_HELP",
]

#: p99 position-to-output latency that people notice (Okamoto et al. 2009).
REQUIREMENT_MS = 40.0
#: Largest p99 limit a protocol may set (``display.max_latency_ms``; the schema's maximum).
MAX_LATENCY_LIMIT_MS = 1000.0
#: Design goal: three refresh periods at 3 kHz.
DESIGN_GOAL_MS = 1.0
#: Default largest fraction of refreshes that may miss their deadline (protocol
#: ``display.max_missed_fraction``): 1 %, about one late refresh in every 33 ms at 3 kHz.
MAX_MISSED_FRACTION = 0.01
#: What a missed deadline is and what to check, for the failing verdict.
MISSED_DEADLINE_HELP = (
    "a missed deadline is a refresh whose output came later than the device's deadline, so "
    "the texture stutters; check that nothing else loads the device or its link (other USB "
    "devices on the hub, power saving, a busy host for an emulator), the cable, and that the "
    "refresh rate suits the device"
)


def missed_verdict(missed: int, refreshes: int, max_fraction: float) -> tuple[bool, str]:
    """Whether the missed deadlines are within ``max_fraction`` of the refreshes, and why.

    ``missed`` and ``refreshes`` are the device's own counts over the measuring window. No
    refresh counted is a failure (nothing was measured).
    """
    if refreshes <= 0:
        return False, "the device counted no refreshes while playing; " + MISSED_DEADLINE_HELP
    frac = missed / refreshes
    what = f"{missed} of {refreshes} refreshes missed their deadline ({100 * frac:.3g} %"
    limit = f"display.max_missed_fraction {100 * max_fraction:.3g} %"
    if frac <= max_fraction:
        return True, f"{what}, within {limit})"
    return False, f"{what}, more than {limit}): {MISSED_DEADLINE_HELP}"


def verdict(
    report: dict,
    max_fraction: float = MAX_MISSED_FRACTION,
    max_latency_ms: float = REQUIREMENT_MS,
) -> tuple[bool, list[str]]:
    """The check's verdict from its report: passed, and one reason per failed criterion
    (latency over ``max_latency_ms``, missed deadlines over ``max_fraction``, too few
    samples)."""
    reasons = []
    pos, rtt = report["position_to_output_ms"], report["command_rtt_ms"]
    samples = int(report.get("samples", 0))
    if pos["n"] < samples or rtt["n"] < samples:
        reasons.append(f"too few samples ({pos['n']} and {rtt['n']} of {samples})")
    if pos["p99"] is None or not pos["p99"] < max_latency_ms:
        reasons.append(
            f"p99 position-to-output latency {pos['p99']} ms is not under "
            f"display.max_latency_ms {max_latency_ms:g} ms"
        )
    ok, why = missed_verdict(
        int(report["missed_deadlines"]), int(report["refreshes"]), float(max_fraction)
    )
    if not ok:
        reasons.append(why)
    return not reasons, reasons


def summarize_ms(values_s: NDArray[np.floating]) -> dict:
    """p50, p99, max and n of durations given in seconds, in milliseconds."""
    v = np.asarray(values_s, dtype=np.float64) * 1000.0
    if v.size == 0:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {
        "p50": float(np.percentile(v, 50)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
        "n": int(v.size),
    }


def check_table(n: int = 2000, dx_um: float = 5.0) -> DisplayTable:
    """A deterministic test table: three cosines and a ramp-free chirp, full int16 range."""
    x = (np.arange(n) + 0.5) * dx_um
    length = n * dx_um
    h = (
        np.cos(2 * np.pi * 3 * x / (2 * length))
        + 0.5 * np.cos(2 * np.pi * 40 * x / (2 * length))
        + 0.25 * np.cos(2 * np.pi * 400 * x / (2 * length))
    )
    counts = np.rint(h / np.max(np.abs(h)) * 32000).astype(np.int16)
    return DisplayTable(counts, dx_um, 1e-4, name="device-check", meta={"raw_bytes": 40000})


@dataclass
class CheckResult:
    """The measurements of one device check (``as_dict`` gives the JSON)."""

    report: dict

    @property
    def passed(self) -> bool:
        """Upload verified, p99 position-to-output latency under the requirement, and missed
        deadlines within the allowed fraction (:func:`verdict`)."""
        return bool(self.report["passed"])

    def as_dict(self) -> dict:
        """JSON-able report."""
        return self.report


def run_check(
    url: str,
    *,
    samples: int = 1000,
    progress: Callable[[str], None] | None = None,
    max_missed_fraction: float = MAX_MISSED_FRACTION,
    max_latency_ms: float = REQUIREMENT_MS,
    **options: Any,
) -> CheckResult:
    """Run the device check on the display at ``url``.

    Parameters
    ----------
    url : str
        Device URL (``socket://``, ``/dev/tty...``, ``loop://``).
    samples : int
        Minimum number of samples for each latency figure (>= 1000 recommended).
    progress : callable, optional
        Called with one-line progress messages.
    max_missed_fraction : float
        Largest fraction of refreshes that may miss their deadline (:func:`missed_verdict`).
    max_latency_ms : float
        The p99 position-to-output latency must be under this (default
        :data:`REQUIREMENT_MS`, 40 ms: what people notice, Okamoto et al. 2009).
    **options
        Passed to :class:`experiment.display.serial_link.SerialDisplay`.
    """
    from experiment.display.serial_link import DeviceTimeout, SerialDisplay
    from experiment.errors import InputError

    if url.strip().lower().startswith("wav://"):
        raise InputError(f"{url}: a WAV sink has no link or timing to check; use a device URL")
    say = progress or (lambda msg: None)
    t_start = time.time()
    raw = _measure(SerialDisplay(url, **options), samples, say)
    rec = raw["telemetry"]
    if rec.size < samples:
        raise DeviceTimeout(
            f"device check: only {rec.size} of {samples} telemetry records arrived; "
            "does the device stream telemetry?"
        )
    return CheckResult(_report(url, t_start, samples, raw, max_missed_fraction, max_latency_ms))


#: Longest wait for the check's telemetry records, and for the next one (s).
TELEMETRY_MAX_S = 30.0
TELEMETRY_IDLE_S = 2.0


def _measure(disp: Any, samples: int, say: Callable[[str], None]) -> dict:
    """Handshake, upload with read-back, ``samples`` pings, then ``samples`` telemetry
    records while playing; the device's status before and after; the display closed."""
    try:
        say("handshake")
        caps = disp.open()
        table = check_table(n=min(2000, int(caps["max_table"])))
        say(f"upload {table.nbytes} bytes")
        upload = disp.upload(0, table, readback=True)
        disp.select(0)
        say(f"ping x{samples}")
        rtts = np.array([disp.ping(i) for i in range(samples)])
        st0 = disp.status()
        disp.set_telemetry(1)
        disp.play()
        refresh = float(caps["refresh_hz"])
        say(f"telemetry x{samples}")
        # the device's refresh rate sets the window, within bounds of our own: a device that
        # claims 1 Hz and sends nothing must not hold the check for 3,000 s
        window = min(TELEMETRY_MAX_S, max(2.0, 3 * samples / refresh))
        rec = disp.collect_telemetry(samples, max_seconds=window, idle_seconds=TELEMETRY_IDLE_S)
        disp.set_telemetry(0)
        disp.stop()
        st1 = disp.status()
        retries = disp.retries_count
        link = disp.link
        bad_rx = link.garbled + link.naks if link else 0
    finally:
        disp.close()
    return {
        "caps": caps,
        "upload": upload,
        "rtts": rtts,
        "telemetry": rec,
        "status_before": st0,
        "status_after": st1,
        "retries": retries,
        "bad_rx": bad_rx,
    }


def _report(
    url: str,
    t_start: float,
    samples: int,
    raw: dict,
    max_missed: float = MAX_MISSED_FRACTION,
    max_latency_ms: float = REQUIREMENT_MS,
) -> dict:
    """The check's JSON report from the raw measurements of :func:`_measure`."""
    rec, st0, st1 = raw["telemetry"], raw["status_before"], raw["status_after"]
    lat = rec["latency_us"].astype(np.float64) / 1e6
    pos_out = summarize_ms(lat)
    rtt = summarize_ms(raw["rtts"])
    idx = rec["index"].astype(np.int64)
    gaps = int(np.sum(np.diff(idx) - 1)) if idx.size > 1 else 0
    missed_window = int(st1["missed_deadlines"] - st0["missed_deadlines"])
    refreshes = int(st1["refreshes"] - st0["refreshes"])
    report = {
        "device": url,
        "vibrotex": __version__,
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t_start)),
        "capabilities": raw["caps"],
        "upload": raw["upload"],
        "command_rtt_ms": rtt,
        "position_to_output_ms": pos_out,
        "missed_deadlines": missed_window,
        "missed_deadlines_in_telemetry": int(np.sum(rec["flags"] & 1)),
        "refreshes": refreshes,
        "missed_fraction": missed_window / refreshes if refreshes > 0 else None,
        "max_missed_fraction": float(max_missed),
        "samples": int(samples),
        "telemetry_records": int(rec.size),
        "telemetry_lost": gaps,
        "retries": int(raw["retries"]),
        "bad_frames_received": int(raw["bad_rx"]),
        "device_bad_frames": int(st1["bad_frames"]),
        "requirement_p99_ms": REQUIREMENT_MS,
        "max_latency_ms": float(max_latency_ms),
        "design_goal_ms": DESIGN_GOAL_MS,
    }
    passed, reasons = verdict(report, max_missed, max_latency_ms)
    report.update(passed=passed, failed_because=reasons)
    return report
