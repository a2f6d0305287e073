"""The WAV sink against a closed-form sine texture: a spatial wavelength lambda stroked at v
gives a tone of f = v / lambda with the texture's amplitude times the calibration."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.io import wavfile

from experiment.codec.textures import Texture
from experiment.display.audio_sink import WavDisplay
from experiment.display.base import open_display
from experiment.display.serial_link import DeviceError
from experiment.display.table import make_table
from experiment.errors import InputError

AMP_UM = 2.0
LAMBDA_MM = 0.4  # 2.5 cycles/mm: 50 half periods in 10 mm (one DCT component)


@pytest.fixture(scope="module")
def table():
    x = (np.arange(20000) + 0.5) * 0.5
    tex = Texture(AMP_UM * np.cos(2 * np.pi * x / (LAMBDA_MM * 1000)), dx_um=0.5, name="cos")
    return make_table(tex, v_min_mm_s=10, v_max_mm_s=200)


def fit_sine(y, rate, f):
    """Least-squares amplitude and phase of a sine at f (plus the residual's RMS)."""
    t = np.arange(y.size) / rate
    basis = np.column_stack([np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    resid = y - basis @ coef
    return float(np.hypot(*coef)), float(np.sqrt(np.mean(resid**2)))


def peak_frequency(y, rate):
    """FFT peak refined by parabolic interpolation (an independent estimate of f)."""
    w = np.hanning(y.size)
    s = np.abs(np.fft.rfft(y * w))
    k = int(np.argmax(s[1:])) + 1
    a, b, c = np.log(s[k - 1 : k + 2])
    return (k + 0.5 * (a - c) / (a - 2 * b + c)) * rate / y.size


def play(url, table):
    d = open_display(url)
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    d.stop()
    d.close()
    return d


@pytest.mark.parametrize(("v", "rate"), [(50.0, 48000), (120.0, 44100), (20.0, 8000)])
def test_volts_calibration_gives_the_closed_form_tone(tmp_path, table, v, rate):
    out = tmp_path / "s.wav"
    play(f"wav://{out}?velocity={v}&rate={rate}&volts_per_um=0.1&full_scale_v=0.5", table)
    got_rate, y = wavfile.read(out)
    assert got_rate == rate and y.dtype == np.float32
    assert y.size == round(10.0 / v * rate)  # one pass over the 10 mm table
    f = v / LAMBDA_MM
    assert peak_frequency(y.astype(float), rate) == pytest.approx(f, rel=2e-3)
    amp, resid = fit_sine(y.astype(float) * 0.5, rate, f)  # back to volts
    assert amp == pytest.approx(AMP_UM * 0.1, rel=2e-3)
    assert resid < 2e-3 * amp
    meta = json.loads((tmp_path / "s.wav.json").read_text())
    assert meta["velocity_mm_s"] == v and meta["calibration"]["unit"] == "V"
    assert meta["table"]["crc32"] == table.crc32 and meta["generator"].startswith("vibrotex")


def test_counts_calibration_and_default(tmp_path, table):
    out = tmp_path / "c.wav"
    play(f"wav://{out}?velocity=50&rate=48000&counts_per_um=10000", table)
    _, y = wavfile.read(out)
    assert y.dtype == np.int16
    amp, _ = fit_sine(y.astype(float), 48000, 50 / LAMBDA_MM)
    assert amp == pytest.approx(AMP_UM * 10000, rel=2e-3)
    play(f"wav://{tmp_path}/d.wav", table)  # default: the table's own counts
    _, y = wavfile.read(tmp_path / "d.wav")
    amp, _ = fit_sine(y.astype(float), 48000, 50 / LAMBDA_MM)
    assert amp == pytest.approx(32767, rel=2e-3)


def test_trajectory_gives_the_speed_dependent_pitch(tmp_path, table):
    traj = tmp_path / "t.csv"
    traj.write_text("t_s,x_mm\n0,0\n0.1,3\n0.2,9\n")  # 30 mm/s then 60 mm/s
    out = tmp_path / "t.wav"
    play(f"wav://{out}?rate=48000&trajectory={traj}&volts_per_um=0.1", table)
    _, y = wavfile.read(out)
    assert y.size == round(0.2 * 48000)
    first, second = y[:4800].astype(float), y[4800:].astype(float)
    assert peak_frequency(first, 48000) == pytest.approx(30 / LAMBDA_MM, rel=0.02)
    assert peak_frequency(second, 48000) == pytest.approx(60 / LAMBDA_MM, rel=0.02)


def test_numbered_plays_and_no_temporary_files_left(tmp_path, table):
    d = open_display(f"wav://{tmp_path}/play{{n}}.wav?duration=0.05")
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    d.play()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "play1.wav",
        "play1.wav.json",
        "play2.wav",
        "play2.wav.json",
    ]


def test_a_second_process_numbers_its_plays_after_the_first(tmp_path, table):
    """A resumed session (another process, the same URL) continues the numbering: the
    first process's plays and sidecars are left as they were (the wheel audit: plays 1-13
    were written over)."""
    import hashlib

    url = f"wav://{tmp_path}/r[1]/{{n}}.wav?duration=0.05"
    (tmp_path / "r[1]").mkdir()
    for _ in range(3):
        play(url, table)  # each a new display, as each process of a session opens its own
    first = {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in (tmp_path / "r[1]").iterdir()
    }
    assert sorted(first) == sorted(f"{i}.wav{j}" for i in (1, 2, 3) for j in ("", ".json"))
    (tmp_path / "r[1]" / "10b.wav").write_bytes(b"")  # not a number of ours: not counted
    d = play(url, table)
    assert [Path(w).name for w in d.written] == ["4.wav"]
    for name, digest in first.items():
        assert hashlib.sha256((tmp_path / "r[1]" / name).read_bytes()).hexdigest() == digest
    (tmp_path / "r[1]" / "12.wav").write_bytes(b"")  # a gap: after the highest
    assert [Path(w).name for w in play(url, table).written] == ["13.wav"]


def test_last_play_number_reads_every_n_of_the_template(tmp_path):
    from experiment.display.audio_sink import last_play_number

    for name in ("s2/p2.wav", "s3/p4.wav", "s7/p7.wav", "s9/x9.wav"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    assert last_play_number(f"{tmp_path}/s{{n}}/p{{n}}.wav") == 7  # s3/p4 is no play of it
    assert last_play_number(f"{tmp_path}/none{{n}}.wav") == 0
    assert last_play_number(f"{tmp_path}/s2/p2.wav") == 0  # no {n}: one file, overwritten
    assert last_play_number(f"{tmp_path}//s{{n}}/./p{{n}}.wav") == 7  # glob normalises a//b


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("wav://x.wav?velocity=-1", "velocity"),
        ("wav://x.wav?rate=12.5", "rate"),
        ("wav://x.wav?volts_per_um=1&counts_per_um=1", "not both"),
        ("wav://x.wav?speed=3", "unknown wav"),
        ("wav://x.wav?velocity=fast", "not a number"),
        ("wav://", "file path"),
    ],
)
def test_bad_options_are_clear_errors(url, match):
    with pytest.raises(InputError, match=match):
        WavDisplay.from_url(url)


def test_clipping_and_order_errors(tmp_path, table):
    d = open_display(f"wav://{tmp_path}/x.wav?volts_per_um=10")
    d.open()
    # a 2 um cosine at 10 V/um is 20 V: refused at upload (the preflight), with what fits
    with pytest.raises(
        InputError, match=r"peaks at 20 V, over the full scale 1 V; .* at most 0\.(5|499)$"
    ):
        d.upload(0, table)
    d = open_display(f"wav://{tmp_path}/x.wav?counts_per_um=20000")
    d.open()
    with pytest.raises(
        InputError, match=r"peaks at (3999\d|40000) counts, over int16; .* at most 1638\d$"
    ):
        d.upload(0, table)
    d = open_display(f"wav://{tmp_path}/x.wav?volts_per_um=0.45")  # 0.9 V: within full scale
    d.open()
    d.upload(0, table)
    with pytest.raises(DeviceError, match="select"):
        d.play()
    d.select(0)
    d.play()
    assert [p.name for p in sorted(tmp_path.iterdir())] == ["x.wav", "x.wav.json"]
    with pytest.raises(DeviceError):
        d.select(7)


def test_a_calibration_too_strong_for_a_stimulus_fails_the_preflight(tmp_path):
    """Every stimulus is uploaded in the preflight (a WAV sink holds them all), so a
    calibration too strong for one of them stops the session before any file is written."""
    from test_runner_fakes import run_options

    from experiment.session.orchestrate import run_protocol

    url = f"wav://{tmp_path}/plays/{{n}}.wav?velocity=50&rate=8000&volts_per_um=10"
    opts = run_options(tmp_path, device=url)
    with pytest.raises(InputError, match=r"table '[0-9a-f]{16}' peaks at .* V, over the full") as e:
        run_protocol(opts)
    assert not (tmp_path / "ds").exists() and not (tmp_path / "plays").exists()
    # every stimulus was checked, and the one suggestion fits them all (the wheel audit: the
    # first table's suggestion, rounded up, was refused again, then the next table's ...)
    message = str(e.value)
    assert re.match(
        r"1[0-9] of 1[0-9] stimuli are too strong for the display's calibration", message
    )
    limit = float(message.rsplit("at most ", 1)[1])
    opts = run_options(tmp_path, device=url.replace("volts_per_um=10", f"volts_per_um={limit}"))
    assert run_protocol(opts).status == "completed"


@settings(derandomize=True, max_examples=300, deadline=None)
@given(st.floats(1e-12, 1e12), st.integers(1, 6))
def test_a_suggested_limit_never_exceeds_the_limit(x, digits):
    from experiment.display.audio_sink import at_most

    got = at_most(x, digits)
    assert got <= x and got >= x * (1 - 10.0 ** (1 - digits)) * (1 - 1e-15)


def test_at_most_rounds_down():
    from experiment.display.audio_sink import at_most

    assert at_most(0.03849, 3) == 0.0384 and at_most(16383.5, 4) == 16380.0
    assert at_most(0.0384, 3) <= 0.0384 and at_most(2.0, 3) == 2.0
