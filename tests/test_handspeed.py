"""The hand speed's pure core (:mod:`experiment.session.handspeed`) against closed forms: a hand
at a constant speed v gives v, a back-and-forth stroke gives its mean |v|, whatever the start of
the 32-bit refresh index (it wraps), and lost records or a position jump are left out."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_runner_fakes import QueuedTelemetry

from experiment.display.messages import TELEMETRY_DTYPE
from experiment.session.handspeed import (
    MIN_INTERVALS,
    HandSpeed,
    Travel,
    mean_speed_mm_s,
    speed_of,
    telemetry_decimation,
    travel,
)

WRAP = 1 << 32


def _records(index: np.ndarray, pos_nm: np.ndarray) -> np.ndarray:
    rec = np.zeros(len(index), TELEMETRY_DTYPE)
    rec["index"] = (np.asarray(index, dtype=np.int64) % WRAP).astype(np.uint32)
    rec["pos_nm"] = np.rint(pos_nm).astype(np.int32)
    return rec


def _triangle_nm(t: np.ndarray, v_mm_s: float, a_mm: float, b_mm: float) -> np.ndarray:
    """A hand going from a to b and back at the constant speed v (positions in nm)."""
    period = 2 * (b_mm - a_mm) / v_mm_s
    phase = np.mod(t, period) / period
    frac = np.where(phase < 0.5, 2 * phase, 2 - 2 * phase)
    return (a_mm + (b_mm - a_mm) * frac) * 1e6


def test_decimation_gives_about_a_hundred_records_a_second():
    assert telemetry_decimation(3000.0) == 30
    assert telemetry_decimation(1000.0) == 10
    assert telemetry_decimation(50.0) == 1  # at least every refresh
    assert telemetry_decimation(1e9) == 65535  # a u16


@settings(max_examples=200, deadline=None)
@given(
    v=st.floats(1.0, 1500.0),
    refresh=st.sampled_from([1000.0, 2000.0, 3000.0, 10000.0]),
    dec=st.integers(1, 200),
    n=st.integers(MIN_INTERVALS + 1, 400),
    start=st.integers(0, WRAP - 1),
    x0=st.floats(-30.0, 30.0),
    sign=st.sampled_from([-1.0, 1.0]),
)
def test_a_hand_at_constant_speed_gives_that_speed(v, refresh, dec, n, start, x0, sign):
    k = np.arange(n, dtype=np.int64) * dec
    t = k / refresh
    if v * dec / refresh > 2.0:  # a record spacing over 2 mm: keep the nm rounding small
        dec = max(1, int(refresh / v))
        k = np.arange(n, dtype=np.int64) * dec
        t = k / refresh
    rec = _records(start + k, (x0 + sign * v * t) * 1e6)
    got = mean_speed_mm_s(rec, refresh)
    assert got is not None
    # positions are whole nanometres: at most 1 nm of error per record over the distance
    assert got == pytest.approx(v, rel=1e-6, abs=2e-6 * refresh / dec)


@settings(max_examples=100, deadline=None)
@given(
    v=st.floats(10.0, 400.0),
    strokes=st.integers(1, 6),
    per_stroke=st.integers(5, 60),
    start=st.integers(WRAP - 5000, WRAP - 1),
)
def test_a_back_and_forth_stroke_gives_its_mean_absolute_speed(v, strokes, per_stroke, start):
    # turns exactly on records: the sampled |dx| is the true distance, the mean |v| is v
    a, b = 20.0, 60.0
    refresh = 3000.0
    period = 2 * (b - a) / v
    t = np.linspace(0.0, strokes * period / 2, strokes * per_stroke + 1)
    k = np.rint(t * refresh).astype(np.int64)
    t = k / refresh  # the records' own times
    rec = _records(start + k, _triangle_nm(t, v, a, b))
    got = travel(rec, refresh)
    true = np.abs(np.diff(_triangle_nm(t, v, a, b))).sum() / 1e6
    assert got.distance_mm == pytest.approx(true, abs=1e-5 * len(t))
    assert got.seconds == pytest.approx((k[-1] - k[0]) / refresh)
    assert speed_of([got]) == pytest.approx(true / got.seconds, rel=1e-6)
    assert speed_of([got]) == pytest.approx(v, rel=0.02)  # k rounded to a refresh


def test_two_speeds_give_the_time_weighted_mean():
    # 0.5 s at 40 mm/s out, then 1 s at 10 mm/s back: 30 mm in 1.5 s = 20 mm/s (not 25)
    k1 = np.arange(0, 1501, 30)
    x1 = k1 / 3000.0 * 40.0
    k2 = np.arange(1530, 4501, 30)
    x2 = 20.0 - (k2 - 1500) / 3000.0 * 10.0
    rec = _records(np.r_[k1, k2], np.r_[x1, x2] * 1e6)
    assert mean_speed_mm_s(rec, 3000.0) == pytest.approx(20.0, rel=1e-6)


def test_stretches_combine_by_distance_over_time():
    assert speed_of([Travel(10.0, 1.0, 100), Travel(30.0, 0.5, 50)]) == pytest.approx(40 / 1.5)
    assert speed_of([Travel(1.0, 0.03, 3)]) is None  # fewer than MIN_INTERVALS
    assert speed_of([]) is None


def test_too_few_records_say_nothing():
    k = np.arange(MIN_INTERVALS) * 30  # MIN_INTERVALS - 1 intervals
    rec = _records(k, k * 1000.0)
    assert mean_speed_mm_s(rec, 3000.0) is None
    assert mean_speed_mm_s(_records(k[:1], k[:1]), 3000.0) is None
    assert mean_speed_mm_s(np.zeros(0, TELEMETRY_DTYPE), 3000.0) is None
    assert travel(_records(np.arange(10) * 30, np.arange(10)), 0.0) == Travel(0.0, 0.0, 0)


def test_the_refresh_index_wraps_at_32_bits():
    k = np.arange(20, dtype=np.int64) * 30
    x = 50.0 * k / 3000.0 * 1e6
    across = _records(WRAP - 300 + k, x)
    assert np.any(np.diff(across["index"].astype(np.int64)) < 0)  # it did wrap
    assert mean_speed_mm_s(across, 3000.0) == pytest.approx(50.0, rel=1e-6)
    assert travel(across, 3000.0) == travel(_records(k, x), 3000.0)


def test_lost_records_and_position_jumps_are_left_out():
    k = np.arange(40, dtype=np.int64) * 30
    x = _triangle_nm(k / 3000.0, 80.0, 20.0, 60.0)
    whole = travel(_records(k, x), 3000.0)
    # a lost frame of 20 records across a turn: the straight line would miss the turn
    keep = np.r_[0:10, 30:40]
    gap = travel(_records(k[keep], x[keep]), 3000.0)
    assert (whole.intervals, gap.intervals) == (39, 9 + 9)  # the gap itself is no interval
    assert gap.distance_mm / gap.seconds == pytest.approx(80.0, rel=1e-6)
    # a glitch of the position: 60 mm in 10 ms (6 m/s) and back
    glitch = x.copy()
    glitch[20] += 60e6
    bad = travel(_records(k, glitch), 3000.0)
    assert bad.intervals == whole.intervals - 2
    assert bad.distance_mm / bad.seconds == pytest.approx(80.0, rel=0.02)
    # a repeated record and one out of order are no intervals
    dup = np.r_[k[:5], k[4], k[5:]]
    assert travel(_records(dup, np.r_[x[:5], x[4], x[5:]]), 3000.0).intervals == 39


@settings(max_examples=100, deadline=None)
@given(
    pos=st.lists(st.integers(-(2**31), 2**31 - 1), min_size=0, max_size=50),
    steps=st.lists(st.integers(0, WRAP - 1), min_size=0, max_size=50),
    refresh=st.floats(1.0, 1e6),
)
def test_any_records_give_a_finite_nonnegative_speed_or_none(pos, steps, refresh):
    n = min(len(pos), len(steps))
    rec = _records(np.cumsum(np.asarray(steps[:n], dtype=np.int64)), np.asarray(pos[:n]))
    got = travel(rec, refresh)
    assert got.distance_mm >= 0 and got.seconds >= 0 and 0 <= got.intervals <= max(0, n - 1)
    speed = mean_speed_mm_s(rec, refresh)
    assert speed is None or (np.isfinite(speed) and 0 <= speed <= 5000.0)


class _Telemetry(QueuedTelemetry):
    """A display that streams: each take returns what was queued since the last one."""

    def __init__(self) -> None:
        self.queued: list[np.ndarray] = []
        self.decimation: int | None = None

    def try_telemetry(self, decimation: int) -> bool:
        self.decimation = decimation
        return True

    def close(self) -> None:
        pass


def _stroke(start: int, v: float, n: int = 20) -> np.ndarray:
    k = start + np.arange(n) * 30
    return _records(k, 10e6 + v * (k - start) / 3000.0 * 1e6)


def test_the_meter_counts_only_what_played_and_sums_free_mode_stretches():
    disp = _Telemetry()
    meter = HandSpeed({"refresh_hz": 3000.0})
    disp.try_telemetry(meter.switched_on(disp))
    assert disp.decimation == 30
    meter.new_presentation()
    disp.queued.append(_stroke(0, 900.0))  # stale: before A started
    meter.playing(disp, 0)
    disp.queued.append(_stroke(1000, 40.0))  # A, 0.19 s
    meter.stopped(disp)
    disp.queued.append(_stroke(2000, 900.0))  # between A and B: not counted
    meter.playing(disp, 1)
    disp.queued.append(_stroke(3000, 60.0))
    meter.stopped(disp)
    meter.playing(disp, 0)  # free mode: back to A, at another speed, twice as long
    disp.queued.append(_stroke(5000, 100.0, n=39))
    meter.stopped(disp)
    a, b = meter.speeds()
    assert b == pytest.approx(60.0, abs=0.01)
    # A: 19 intervals at 40 mm/s and 38 at 100 mm/s, the time-weighted mean
    assert a == pytest.approx((19 * 40 + 38 * 100) / 57, abs=0.01)
    meter.new_presentation()
    assert meter.speeds() == (None, None)


def test_displays_without_telemetry_give_null_speeds():
    class Plain:
        def close(self) -> None:
            pass

    meter = HandSpeed({"refresh_hz": 3000.0})
    assert meter.decimation_for(Plain()) is None and not meter.pending(Plain())
    meter.new_presentation()
    meter.playing(Plain(), 0)
    meter.stopped(Plain())
    assert meter.speeds() == (None, None)
    no_rate = HandSpeed({"slots": 8})  # capabilities without a refresh rate
    assert no_rate.decimation_for(_Telemetry()) is None and not no_rate.pending(_Telemetry())
    assert no_rate.speeds() == (None, None)


def test_telemetry_is_asked_for_once_per_display():
    meter = HandSpeed({"refresh_hz": 3000.0})
    first, second = _Telemetry(), _Telemetry()
    assert meter.pending(first)
    assert meter.switched_on(first) == 30
    assert not meter.pending(first)
    assert meter.pending(second)  # a reconnect's new display: its handshake turned it off
