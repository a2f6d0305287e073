"""Display tables: resolution from the scene, band-limited resampling, int16 scaling and the
mirrored playback geometry, checked against closed forms."""

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec.textures import Texture
from experiment.display.emulator.tables import StoredTable
from experiment.display.table import (
    DisplayTable,
    make_table,
    sample_mirrored,
    table_resolution_um,
)
from experiment.errors import InputError

SETTINGS = settings(derandomize=True, max_examples=100, deadline=None)
N, DX = 20000, 0.5  # the paper's profiles: 10 mm at 0.5 um


def cosine_texture(cycles_per_mm, amp=1.0, n=N, dx=DX):
    x = (np.arange(n) + 0.5) * dx
    return Texture(amp * np.cos(2 * np.pi * cycles_per_mm * x / 1000.0), dx_um=dx, name="cos")


def test_resolution_closed_form():
    dx, u = table_resolution_um(refresh_hz=3000, v_min_mm_s=10, v_max_mm_s=200, band_hz=1000)
    assert u == pytest.approx(1000 / 10) and dx == pytest.approx(1000 / (2 * 100))
    # the band cannot exceed the refresh Nyquist limit: 3000/2 at v_min 5 -> 300 /mm
    dx, u = table_resolution_um(refresh_hz=3000, v_min_mm_s=5, v_max_mm_s=5, band_hz=5000)
    assert u == pytest.approx(1500 / 5)
    # alias-free: at most refresh / (2 v_max) cycles per mm
    dx, u = table_resolution_um(
        refresh_hz=3000, v_min_mm_s=10, v_max_mm_s=200, band_hz=1000, alias_free=True
    )
    assert u == pytest.approx(3000 / 400) and dx == pytest.approx(1000 / 15)


def test_paper_profile_upload_size_against_raw():
    # the Nyquist grid of 100 /mm (5 um, 2,000 samples), four times finer
    t = make_table(cosine_texture(7.0), v_min_mm_s=10, v_max_mm_s=200)
    assert (t.n, t.dx_um, t.nbytes) == (8000, 1.25, 16000)
    assert t.meta["raw_bytes"] == 40000 and t.meta["size_ratio"] == pytest.approx(0.4)
    assert t.length_um == pytest.approx(N * DX)
    # components k = 0 .. 2 L u_max = 2 * 10 mm * 100 /mm: the band edge included
    assert t.meta["band_components"] == 2001


def _device_output(table, v_mm_s, f_hz, refresh_hz=3000.0, seconds=4.0):
    """Amplitude at ``f_hz`` of what the device plays at constant velocity: the table sampled
    at the hand position every refresh (linear interpolation, as the emulator and the
    firmware), projected on cos and sin at f (a whole number of periods)."""
    t = np.arange(int(seconds * refresh_hz)) / refresh_hz
    y = table.sample_um(1000.0 + v_mm_s * 1000.0 * t)
    y = y - y.mean()
    c, s = np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t)
    return float(np.hypot(2 * np.mean(y * c), 2 * np.mean(y * s)))


@pytest.mark.parametrize("f_hz", [125.0, 250.0, 500.0, 750.0, 1000.0])
def test_the_device_plays_every_in_band_component_at_its_amplitude(f_hz):
    """A 1 um cosine of f = v u, played as the device plays a table (linear interpolation at
    the hand position, 3 kHz), keeps its amplitude within the interpolation's sinc^2 gain
    (OVERSAMPLING) less the images folded onto it: at the paper's 50 mm/s and a 1 kHz band
    the band edge keeps 0.93 (on the Nyquist grid it kept 0.41 and 500 Hz 0.79)."""
    from experiment.display.table import interpolation_gain

    v = 50.0
    t = make_table(cosine_texture(f_hz / v), v_min_mm_s=v, v_max_mm_s=v, band_hz=1000.0)
    amp = _device_output(t, v, f_hz)
    gain = interpolation_gain(f_hz / v, t.dx_um)
    assert gain >= 0.949
    assert gain - 0.02 <= amp <= 1.0 + 1e-3


def test_a_coarse_source_is_interpolated_for_the_device_too():
    """A profile sampled at 5 um (a profilometer's spacing) under a 10-200 mm/s scene: the
    table is four times finer than its Nyquist grid although the source is not (the review:
    the table stayed at the source's 2,000 samples, and 900 Hz came out at half amplitude)."""
    from experiment.display.table import interpolation_gain

    tex = cosine_texture(90.0, n=2000, dx=5.0)
    t = make_table(tex, v_min_mm_s=10, v_max_mm_s=200)
    assert (t.n, t.dx_um, t.meta["band_components"]) == (8000, 1.25, 2000)
    assert t.meta["interpolation_loss_db"] <= 0.45
    amp = _device_output(t, 10.0, 900.0, seconds=2.0)
    assert interpolation_gain(90.0, t.dx_um) - 0.02 <= amp <= 1.0 + 1e-3


def test_interpolation_gain_is_the_linear_interpolants_fundamental():
    """sinc^2(u dx) against a second method: the fundamental of a sampled cosine's linear
    interpolant, evaluated on a fine grid over whole periods and projected on the cosine."""
    from experiment.display.table import interpolation_gain

    # (at 2 samples a period the first image lies on the component itself)
    for samples_per_period in (2.5, 3.0, 4.0, 8.0, 16.0):
        dx, u = 1.0, 1.0 / samples_per_period  # um, cycles/um
        centres = (np.arange(4096) + 0.5) * dx
        x = np.linspace(64.0, 64.0 + 64.0 / u, 2**16, endpoint=False)  # inside the samples
        y = np.interp(x, centres, np.cos(2 * np.pi * u * centres + 0.3))
        got = np.hypot(
            2 * np.mean(y * np.cos(2 * np.pi * u * x)), 2 * np.mean(y * np.sin(2 * np.pi * u * x))
        )
        assert interpolation_gain(u * 1000.0, dx) == pytest.approx(got, abs=2e-4)


def test_the_table_keeps_the_codecs_band():
    """The table holds the components the codec's band limit K counts (k <= 2 L u_max, the
    band edge included) and none above, however much finer its grid is."""
    from experiment.codec.pipeline import CodecParams
    from experiment.codec.scene import band_limit

    tex = cosine_texture(3.0)
    params = CodecParams("linear", 14, skin_limit_hz=1000.0, velocity_mm_s=50.0)
    t = make_table(tex, v_min_mm_s=50.0, v_max_mm_s=50.0, band_hz=1000.0)
    assert t.meta["band_components"] == band_limit(tex, params) == 401
    assert t.n == 4 * 400
    edge = make_table(cosine_texture(20.0), v_min_mm_s=50, v_max_mm_s=50, band_hz=1000.0)
    above = make_table(cosine_texture(20.05), v_min_mm_s=50, v_max_mm_s=50, band_hz=1000.0)
    x = (np.arange(edge.n) + 0.5) * edge.dx_um  # 20 /mm = 1 kHz, k = 400: kept
    want = np.cos(2 * np.pi * 20.0 * x / 1000.0)
    assert np.max(np.abs(edge.heights_um() - want)) <= edge.um_per_count * 0.5 + 1e-9
    # 20.05 /mm is k = 401, the first component above the band: nothing of it is left (the
    # round-off that is left is scaled to full range, so its micrometres are compared)
    assert np.max(np.abs(above.heights_um() - above.offset_um)) < 1e-9


@pytest.mark.parametrize("u", [1.0, 7.0, 50.0, 90.0])
def test_in_band_cosine_is_kept_exactly(u):
    # a cosine with an integer number of half periods over 10 mm is one DCT component
    amp = 3.0
    t = make_table(cosine_texture(u, amp), v_min_mm_s=10, v_max_mm_s=200)
    x = (np.arange(t.n) + 0.5) * t.dx_um
    want = amp * np.cos(2 * np.pi * u * x / 1000.0)
    assert np.max(np.abs(t.heights_um() - want)) <= t.um_per_count * 0.5 + 1e-9
    assert int(np.max(np.abs(t.heights))) == 32767  # full int16 range used


def test_out_of_band_component_is_removed_not_aliased():
    lo, hi = cosine_texture(20.0), cosine_texture(150.0)  # 150 /mm > 100 /mm cut-off
    tex = Texture(lo.values + hi.values, dx_um=DX)
    t = make_table(tex, v_min_mm_s=10, v_max_mm_s=200)
    x = (np.arange(t.n) + 0.5) * t.dx_um
    want = np.cos(2 * np.pi * 20.0 * x / 1000.0)
    assert np.max(np.abs(t.heights_um() - want)) < 2e-3  # the 150 /mm part left no alias


def test_fixed_scale_and_overflow():
    t = make_table(cosine_texture(5.0, 2.0), v_min_mm_s=10, v_max_mm_s=100, um_per_count=1e-3)
    peak = 2.0 * np.cos(2 * np.pi * 5.0 * (t.dx_um / 2) / 1000.0)  # first cell centre
    assert t.um_per_count == 1e-3 and int(np.max(t.heights)) == round(peak / 1e-3)
    with pytest.raises(InputError, match="exceeds int16"):
        make_table(cosine_texture(5.0, 2.0), v_min_mm_s=10, v_max_mm_s=100, um_per_count=1e-5)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(v_min_mm_s=0, v_max_mm_s=10),
        dict(v_min_mm_s=20, v_max_mm_s=10),
        dict(v_min_mm_s=10, v_max_mm_s=10, band_hz=float("nan")),
        dict(v_min_mm_s=10, v_max_mm_s=10, refresh_hz=-1),
    ],
)
def test_bad_scene_is_a_clear_error(kwargs):
    with pytest.raises(InputError):
        make_table(cosine_texture(5.0), **kwargs)


def test_time_signals_and_huge_tables_are_refused():
    with pytest.raises(InputError, match="profile"):
        make_table(Texture(np.ones(10), kind="time", rate_hz=100), v_min_mm_s=1, v_max_mm_s=2)
    with pytest.raises(InputError, match="limit"):
        make_table(cosine_texture(5.0), v_min_mm_s=1, v_max_mm_s=2, max_samples=1000)


def test_mirrored_playback_is_the_dct_extension():
    # cos(pi k (x/dx - 1/2 + 1/2) / N) is even about both table ends: playing the table
    # mirrored reproduces it for every x, including beyond the table and negative x.
    n, dx, k = 400, 5.0, 7
    centres = (np.arange(n) + 0.5) * dx
    f = lambda x: np.cos(np.pi * k * x / (n * dx))  # noqa: E731
    x = np.linspace(-3 * n * dx, 5 * n * dx, 20001)
    got = sample_mirrored(f(centres), dx, x)
    h = np.pi * k / n  # linear interpolation error bound: (h^2 / 8) max |f''|
    assert np.max(np.abs(got - f(x))) <= h * h / 8 + 1e-12
    assert np.allclose(sample_mirrored(f(centres), dx, centres), f(centres))


@SETTINGS
@given(
    st.lists(st.integers(-32768, 32767), min_size=1, max_size=50),
    st.floats(0.1, 100),
    st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=50),
)
def test_emulator_sampler_agrees_with_reference(values, dx, xs):
    h = np.asarray(values, np.int16)
    x = np.sort(np.asarray(xs))
    ref = sample_mirrored(h, dx, x)
    got = StoredTable(h, dx, 1.0, 0).sample(x)
    assert np.allclose(got, ref, atol=1e-6 * 32768)
    assert np.all(got <= h.max() + 1e-6) and np.all(got >= h.min() - 1e-6)


def test_table_validation_and_crc():
    t = DisplayTable(np.array([1, -2, 3], np.int16), 5.0, 1e-3)
    assert t.to_bytes() == b"\x01\x00\xfe\xff\x03\x00"
    import zlib

    assert t.crc32 == zlib.crc32(t.to_bytes())
    with pytest.raises(InputError):
        DisplayTable(np.array([40000]), 5.0, 1.0)
    with pytest.raises(InputError):
        DisplayTable(np.array([1], np.int16), 0.0, 1.0)


def test_cli_device_table_reports_the_derivation(capsys):
    import json

    from experiment.cli import main

    assert main(["device", "table", "synthetic:wood:1", "--v-min", "20", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dx_um"] == pytest.approx(20 / (8 * 1000) * 1000)  # v_min / (8 band), in um
    assert (info["samples"], info["bytes"], info["raw_bytes"]) == (4000, 8000, 40000)
    assert main(["device", "table", "synthetic:wood"]) == 0
    out = capsys.readouterr().out
    assert "40 % of the raw profile" in out and "the band edge 0.45 dB down" in out
    assert main(["device", "table", "synthetic:nope"]) == 2


_SCENES = [
    {"v_min_mm_s": 10.0, "v_max_mm_s": 200.0},
    {"v_min_mm_s": 50.0, "v_max_mm_s": 50.0},
    {"v_min_mm_s": 0.5, "v_max_mm_s": 5.0, "band_hz": 1000.0},  # table as fine as the source
]


@pytest.mark.parametrize("scene", _SCENES)
@pytest.mark.parametrize(
    "params",
    [
        {"method": "linear", "levels": 14},
        {"method": "log", "levels": 10, "skin_limit_hz": None},
        {"method": "threshold", "shift_db": 0.0},
        {"method": "perceptual", "step": 0.3},
        {"method": "none", "skin_limit_hz": None},
    ],
    ids=lambda p: p["method"],
)
def test_table_from_vtc_equals_the_table_of_the_decoded_profile(scene, params):
    """The display-resolution decoder (an IDCT of N_out points from the in-band spectrum)
    gives the table that decoding to N samples and re-transforming gives, to one count."""
    from experiment.codec.pipeline import CodecParams, decode, encode
    from experiment.codec.textures import synthetic
    from experiment.display.table import table_from_vtc

    tex = synthetic("sandpaper")
    data = encode(tex, CodecParams(**params)).data
    ref = make_table(decode(data).texture, **scene)
    fast = table_from_vtc(data, **scene)
    assert (fast.n, fast.dx_um) == (ref.n, ref.dx_um)
    # the perceptual envelope multiplies after resampling: a few counts, not round-off
    rel, counts = (1e-3, 8) if params["method"] == "perceptual" else (1e-9, 1)
    assert fast.um_per_count == pytest.approx(ref.um_per_count, rel=rel)
    assert fast.offset_um == pytest.approx(ref.offset_um, abs=rel * ref.um_per_count * 32767)
    diff = np.abs(fast.heights.astype(int) - ref.heights.astype(int))
    assert diff.max() <= counts
    assert fast.meta["source_samples"] == ref.meta["source_samples"] == tex.n


def test_table_from_vtc_refuses_time_signals():
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.display.table import table_from_vtc

    sig = Texture(values=np.random.default_rng(0).normal(size=3000), kind="time", rate_hz=1e4)
    with pytest.raises(InputError, match="height profile"):
        table_from_vtc(encode(sig, CodecParams("linear", 8)).data, v_min_mm_s=10, v_max_mm_s=20)


def test_render_runs_no_full_length_inverse_transform(monkeypatch):
    """render() must not call the N-point inverse DCT (or any forward DCT)."""
    from experiment.codec import dct as dctmod
    from experiment.codec.decoder import render
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.codec.textures import synthetic

    tex = synthetic("wood")
    data = encode(tex, CodecParams("linear", 14)).data
    sizes = []
    real = dctmod.sfft

    def spy(c, *args, n=None, **kwargs):
        sizes.append(n if n is not None else len(c))
        return real.idct(c, *args, n=n, **kwargs)

    def forward(*args, **kwargs):
        pytest.fail("forward DCT in render")

    # every transform of the dct module goes through its scipy.fft: spy on that
    monkeypatch.setattr(dctmod, "sfft", SimpleNamespace(idct=spy, dct=forward))
    out = render(data, 400)
    assert out.values.size == 400 and sizes == [400]
