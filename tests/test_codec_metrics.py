"""ST-SIM and SPQI (vibromaf) beside the codec, and rate control (``--target``)."""

import builtins
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiment.codec import metrics, ratecontrol
from experiment.codec.pipeline import CodecParams, compress, decode
from experiment.codec.textures import Texture, load, synthetic
from experiment.errors import InputError

REAL_FILE = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL_FILE = REAL_FILE / "G1EpoxyRasterPlate_Movement_X_test1.txt"

vibromaf = pytest.importorskip("vibromaf", reason="the optional extra vibrotex[metrics]")


def _vibromaf_scores(ref, dist):
    """The metrics straight from vibromaf, on signals already at 8 kHz and full scale."""
    from vibromaf.metrics.spqi import spqi
    from vibromaf.metrics.stsim import st_sim

    with np.errstate(divide="ignore"):
        return st_sim(dist, ref), spqi(dist, ref)


def test_identical_signals_score_one():
    tex = synthetic("wood")
    q = metrics.objective_quality(tex, tex)
    assert (q.stsim, q.spqi) == (1.0, 1.0)


def test_scores_are_vibromaf_on_the_resampled_signals():
    """Our wrapper against an independent path: resample_poly by hand, then vibromaf."""
    from scipy.signal import resample_poly

    rng = np.random.default_rng(0)
    x = rng.normal(size=10000)
    y = x + 0.3 * rng.normal(size=10000)
    a, b = Texture(x, kind="time", rate_hz=10000.0), Texture(y, kind="time", rate_hz=10000.0)
    q = metrics.objective_quality(a, b)
    ref, dist = resample_poly(x, 4, 5), resample_poly(y, 4, 5)
    peak = np.abs(ref).max()
    st, sp = _vibromaf_scores(ref / peak, dist / peak)
    assert q.stsim == pytest.approx(st, rel=1e-12) and q.spqi == pytest.approx(sp, rel=1e-12)
    assert 0 < q.stsim < 1 and 0 < q.spqi < 1


def test_profiles_are_scored_as_played_at_the_scene_velocity():
    tex = synthetic("wood")  # 0.5 um: at 50 mm/s 100 kHz, 20,000 samples -> 1,600 at 8 kHz
    assert metrics.scene_rate_hz(tex, 50.0) == pytest.approx(100_000.0)
    assert metrics.to_metric_rate(tex.values, 100_000.0).size == 1600
    assert metrics.scene_rate_hz(Texture(np.zeros(5), kind="time", rate_hz=3e3)) == 3e3


def test_too_short_signals_have_no_score():
    tex = Texture(np.random.default_rng(1).normal(size=400), kind="time", rate_hz=8000.0)
    q = metrics.objective_quality(tex, tex)
    assert q.stsim is None and "too short" in q.reason


def test_missing_extra_is_one_line_naming_it(monkeypatch):
    real_import = builtins.__import__

    def no_vibromaf(name, *args, **kw):
        if name.startswith("vibromaf"):
            raise ImportError(name)
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_vibromaf)
    q = metrics.objective_quality(synthetic("wood"), synthetic("wood"))
    assert q.stsim is None and "vibrotex[metrics]" in q.reason and "\n" not in q.reason
    with pytest.raises(InputError, match=r"vibrotex\[metrics\]"):
        metrics.require_metrics()
    with pytest.raises(InputError, match=r"vibrotex\[metrics\]"):
        ratecontrol.search(
            synthetic("wood"), CodecParams("linear", 4), ratecontrol.Target("stsim", 0.9)
        )


def test_compress_report_carries_stsim_and_spqi():
    rep = compress(synthetic("wood"), CodecParams("linear", 14), quality=True)
    d = rep.as_dict()
    assert 0 < d["stsim"] <= 1 and 0 < d["spqi"] <= 1
    assert "stsim" not in compress(synthetic("wood"), CodecParams("linear", 14)).as_dict()


# ------------------------------------------------------------------------ rate control


@pytest.mark.parametrize(
    "text,kind,value",
    [("stsim:0.95", "stsim", 0.95), ("SNR:12", "snr", 12.0), ("size:7", "size", 7.0)],
)
def test_parse_target(text, kind, value):
    t = ratecontrol.parse_target(text)
    assert (t.kind, t.value) == (kind, value)


@pytest.mark.parametrize("text", ["stsim", "ssim:0.9", "stsim:1.5", "size:-1", "snr:nan", "snr:x"])
def test_bad_targets_are_one_line_errors(text):
    with pytest.raises(InputError) as exc:
        ratecontrol.parse_target(text)
    assert "\n" not in str(exc.value)


def test_search_finds_the_boundary_of_a_monotone_measure_in_few_settings():
    """A fake evaluation: SNR = L dB, size = L %: the smallest L with SNR >= 37.5 is 38."""
    calls = []

    def fake(texture, params, kind):
        calls.append(params.levels)
        return None, {"ratio": params.levels / 100, "snr_db": float(params.levels), "stsim": None}

    tex = synthetic("wood")
    out = ratecontrol.search(
        tex, CodecParams("linear", 4), ratecontrol.Target("snr", 37.5), evaluate=fake
    )
    assert out.params.levels == 38 and out.met
    grid = 4096 - 2 + 1
    assert len(calls) <= 2 + math.ceil(math.log2(grid)) and len(set(calls)) == len(calls)
    calls.clear()
    out = ratecontrol.search(
        tex, CodecParams("linear", 4), ratecontrol.Target("size", 12.34), evaluate=fake
    )
    assert out.params.levels == 12


def test_snr_target_on_wood_meets_it_and_the_next_coarser_level_does_not():
    tex = synthetic("wood")
    out = ratecontrol.search(
        tex, CodecParams("linear", 4, quantizer="midtread"), ratecontrol.Target("snr", 12.0)
    )
    assert out.report.errors.snr_db >= 12.0
    coarser = compress(tex, CodecParams("linear", out.params.levels - 1, quantizer="midtread"))
    assert coarser.errors.snr_db < 12.0


def test_size_target_fits_and_the_next_finer_step_does_not():
    tex = synthetic("sandpaper")
    out = ratecontrol.search(
        tex,
        CodecParams("perceptual", step=1.0, skin_limit_hz=None),
        ratecontrol.Target("size", 2.0),
    )
    assert out.report.encoded.stats.ratio <= 0.02
    finer = compress(tex, CodecParams("perceptual", step=out.value / 1.01, skin_limit_hz=None))
    assert finer.encoded.stats.ratio > 0.02


def test_unreachable_target_is_a_one_line_error():
    with pytest.raises(InputError, match="not reached") as exc:
        ratecontrol.search(
            synthetic("wood"), CodecParams("linear", 4), ratecontrol.Target("size", 0.01)
        )
    assert "\n" not in str(exc.value)


def test_method_none_has_nothing_to_search():
    with pytest.raises(InputError, match="no parameter"):
        ratecontrol.free_parameter(CodecParams())


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "experiment.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        check=False,
    )


@pytest.mark.slow
def test_real_recording_reaches_stsim_095_within_7_percent(tmp_path):
    """Issue 13 goal, end to end: ``compress --target stsim:0.95 --method perceptual`` on the
    real recording (10 kHz, band limit none), then the file is decoded by ``decompress``
    and scored here, independently of the codec: our own resampling and vibromaf."""
    from scipy.signal import resample_poly

    if not REAL_FILE.is_file():
        pytest.skip(f"real recording not found at {REAL_FILE}")
    out = tmp_path / "real.vtc"
    args = ["compress", str(REAL_FILE), "--rate", "10000", "--band-hz", "none"]
    args += ["--method", "perceptual", "--target", "stsim:0.95", "-o", str(out), "--json"]
    r = _cli(*args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert out.stat().st_size == report["compressed_bytes"]
    x = np.loadtxt(REAL_FILE)
    assert out.stat().st_size <= 0.07 * 2 * x.size
    back = tmp_path / "back.npy"
    r = _cli("decompress", str(out), "-o", str(back), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    y = np.load(back)["value"]  # a structured array: t_s, value
    ref, dist = resample_poly(x, 4, 5), resample_poly(y, 4, 5)
    peak = np.abs(ref).max()
    st, _ = _vibromaf_scores(ref / peak, dist / peak)
    assert st >= 0.95
    assert report["stsim"] == pytest.approx(st, abs=1e-9)
    assert report["rate_control"]["met"] and report["rate_control"]["parameter"] == "step"


def test_cli_compress_json_has_stsim_and_spqi(tmp_path):
    r = _cli(
        "compress",
        "synthetic:wood",
        "--levels",
        "14",
        "-o",
        str(tmp_path / "w.vtc"),
        "--json",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert 0 < d["stsim"] <= 1 and 0 < d["spqi"] <= 1
    back = decode((tmp_path / "w.vtc").read_bytes()).texture
    assert d["stsim"] == pytest.approx(metrics.objective_quality(synthetic("wood"), back).stsim)


def test_cli_unreachable_target_exits_2_with_one_line(tmp_path):
    out = tmp_path / "w.vtc"
    r = _cli(
        "compress",
        "synthetic:wood",
        "--method",
        "linear",
        "--target",
        "size:0.01",
        "-o",
        str(out),
        cwd=tmp_path,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "not reached" in r.stderr and not out.exists()


_BLOCKED = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "vibromaf":
            raise ImportError(name)
sys.meta_path.insert(0, Block())
from experiment.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_cli_without_the_extra_says_so_in_one_line(tmp_path):
    out = tmp_path / "w.vtc"
    args = ["compress", "synthetic:wood", "--levels", "14", "-o", str(out), "--json"]
    r = subprocess.run(
        [sys.executable, "-c", _BLOCKED, *args], capture_output=True, text=True, cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["stsim"] is None and d["spqi"] is None
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "vibrotex[metrics]" in lines[0]
    r = subprocess.run(
        [sys.executable, "-c", _BLOCKED, *args, "--target", "stsim:0.9"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "vibrotex[metrics]" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_loaded_real_recording_is_a_time_signal():
    if not REAL_FILE.is_file():
        pytest.skip(f"real recording not found at {REAL_FILE}")
    tex = load(REAL_FILE, rate_hz=10000.0)
    assert tex.kind == "time" and tex.n == 48000


def test_a_target_is_named_as_it_was_given():
    """``--target stsim:0.9999999`` was reported as ``stsim:1`` (the input audit)."""
    from experiment.codec.ratecontrol import parse_target

    for text in ("stsim:0.95", "snr:20", "size:7", "stsim:0.9999999", "snr:12.5"):
        assert str(parse_target(text)) == text
