"""The vibrotex texture codec: the lossy methods of Okamoto & Yamada (2013), then entropy coding.

Pipeline (``encode``):

0. DC and trend (:mod:`experiment.codec.detrend`): the mean (``detrend="mean"``, the
   default) or a least-squares line (``"linear"``) is removed and stored exactly in the
   header; the decoder adds it back. ``"none"`` keeps the paper's pipeline, C_0 included.
1. Spectrum: orthonormal DCT-II C_k of the N-sample AC part (:mod:`experiment.codec.dct`).
2. Band limit: keep k < K, the components that the display can render (temporal frequency
   at most refresh/2 at the fastest velocity of the scene) and the skin can feel (at most
   the skin limit, 1 kHz by default, at the slowest velocity). ``skin_limit_hz=None`` keeps
   every component, as in the paper.
3. Threshold truncation (``threshold*`` methods): zero every component whose peak amplitude
   20 log10(|C_k| sqrt(2/N) / 1 um) lies below T(f_k) + b0 (Sec. 3.4). With a velocity range,
   a component is kept if it is above the shifted threshold at any velocity of the range.
   The mean (k = 0) is not a vibration and is always kept. A time signal's amplitudes are
   converted to displacement first (velocity / (2 pi f), acceleration / (2 pi f)^2;
   :mod:`experiment.codec.units`); a signal of unknown unit (``arb``) is refused.
4. Quantization of what survives (:mod:`experiment.codec.quantize`): linear between min and max in
   L steps (the paper's definition), its mid-tread variant, or log quantization, whose levels
   span at most ``log_range_db`` below each sign's maximum (smaller values go to the zero map).
5. Lossless stage (:mod:`experiment.codec.streams`): canonical Huffman coding of the indices
   (or fixed length), and a zero map of the stored positions (bitmap, Huffman-coded run
   lengths, or a short position list, whichever is smallest). A dominant level (the mid-tread zero, or over the full band the
   mid-rise level nearest zero) leaves the Huffman stream, which cannot go below one bit a
   symbol, and the positions the map leaves out take it (the header's ``fill``).
6. The ``.vtc`` container (:mod:`experiment.codec.bitstream`) with a CRC-32.

``decode`` inverts steps 6-4 bit for bit and returns the inverse DCT, zero-padded to N, plus
the removed trend. :func:`evaluate` measures errors and SNR on the AC part, what is felt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec import dct as dctmod
from experiment.codec import geometric, units
from experiment.codec import perceptual as pq
from experiment.codec.bitstream import METHODS, Header, pack, written_version
from experiment.codec.decoder import Decoded, decode, spectrum_of, synthesize
from experiment.codec.detrend import DETRENDS, Trend, remove_trend
from experiment.codec.entropy import CODERS, code_indices, stream_entropy_bits
from experiment.codec.evaluation import ErrorStats, evaluate
from experiment.codec.quantize import QuantParams, dequantize, quantize, within_log_range
from experiment.codec.scene import (
    band_limit,
    log_range_db,
    scene_threshold_db,
)
from experiment.codec.spectra import TextureSpectra
from experiment.codec.streams import zeromap_block
from experiment.codec.textures import Texture
from experiment.codec.threshold import DEFAULT_CURVE
from experiment.errors import CodecError

#: Components below LOG_FLOOR_EPS * eps * ||C||_2 are round-off, zeroed before log quantization.
LOG_FLOOR_EPS = 16.0

__all__ = [
    "CodecParams",
    "Encoded",
    "Decoded",
    "CompressionStats",
    "ErrorStats",
    "encode",
    "decode",
    "evaluate",
    "compress",
    "band_limit",
    "paper_ratio",
    "synthesize",
]


@dataclass(frozen=True)
class CodecParams:
    """Parameters of one compression (see the module docstring).

    Parameters
    ----------
    method : {"none", "linear", "log", "threshold", "threshold+linear", "threshold+log"}
    levels : int or None
        L, the number of quantization levels (linear and log methods).
    shift_db : float or None
        b0, the shift of the threshold curve in dB (threshold methods).
    quantizer : {"paper", "midtread"}
        Linear quantizer definition; ``"paper"`` replicates Okamoto & Yamada.
    velocity_mm_s : float
        Hand velocity assumed for the spectra (the paper: 50 mm/s).
    velocity_range_mm_s : (float, float) or None
        [v_min, v_max] of the scene, for velocity-robust truncation and the band limit.
    skin_limit_hz : float or None
        Highest frequency the skin is taken to feel; None keeps every component.
    refresh_hz : float
        Display refresh rate; components above refresh/2 at v_max cannot be rendered.
    entropy : {"auto", "huffman", "rans", "fixed"}
        Coder of the symbol section; ``auto`` (default) takes the smallest of Huffman,
        rANS and the fill variants (:mod:`experiment.codec.entropy`).
    step : float or None
        Relative step w of the perceptual quantizer (a Weber fraction of the signal's RMS;
        :mod:`experiment.codec.perceptual`).
    curve : str
        Threshold curve name (see :data:`experiment.codec.threshold.CURVE_NAMES`) or CSV path.
    detrend : {"mean", "linear", "none"}
        What is removed before the DCT and stored exactly (:mod:`experiment.codec.detrend`).
    log_range_db : float or None
        Log quantizer: levels span at most this many dB below each sign's maximum; smaller
        values go to the zero map. None: for ``threshold+log`` down to the lowest shifted
        threshold of the band, else :data:`experiment.codec.scene.DEFAULT_LOG_RANGE_DB` (60 dB).
    """

    method: str = "none"
    levels: int | None = None
    shift_db: float | None = None
    quantizer: str = "paper"
    velocity_mm_s: float = 50.0
    velocity_range_mm_s: tuple[float, float] | None = None
    skin_limit_hz: float | None = 1000.0
    refresh_hz: float = 3000.0
    entropy: str = "auto"
    curve: str = DEFAULT_CURVE
    step: float | None = None
    detrend: str = "mean"
    log_range_db: float | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise CodecError(f"unknown method {self.method!r} (choose from {', '.join(METHODS)})")
        quant = self.method in ("linear", "log", "threshold+linear", "threshold+log")
        thresh = self.method.startswith("threshold")
        if quant and self.levels is None:
            raise CodecError(f"method {self.method} needs --levels L")
        if not quant and self.levels is not None:
            raise CodecError(f"method {self.method} takes no levels (got L={self.levels})")
        if self.levels is not None and (
            isinstance(self.levels, bool) or not isinstance(self.levels, int | np.integer)
        ):
            raise CodecError(f"levels must be an integer, got {self.levels!r}")
        if thresh and (self.shift_db is None or not math.isfinite(self.shift_db)):
            raise CodecError(f"method {self.method} needs a finite --shift b0 in dB")
        if not thresh and self.shift_db is not None:
            raise CodecError(f"method {self.method} takes no shift (got b0={self.shift_db})")
        if self.quantizer not in ("paper", "midtread"):
            raise CodecError(f"unknown linear quantizer {self.quantizer!r} (paper or midtread)")
        if self.entropy not in CODERS:
            raise CodecError(
                f"unknown entropy coder {self.entropy!r} (choose from {', '.join(CODERS)})"
            )
        if self.method == "perceptual":
            if self.step is None or not math.isfinite(self.step) or self.step <= 0:
                raise CodecError("method perceptual needs a positive finite --step")
            if self.entropy == "fixed":
                raise CodecError("method perceptual has no fixed-length code (auto, huffman, rans)")
        elif self.step is not None:
            raise CodecError(f"method {self.method} takes no step (got step={self.step})")
        _check_dc_and_range(self.method, self.detrend, self.log_range_db)
        _positive("velocity", self.velocity_mm_s)
        _positive("refresh rate", self.refresh_hz)
        if self.skin_limit_hz is not None:
            _positive("skin limit", self.skin_limit_hz)
        if self.velocity_range_mm_s is not None:
            lo, hi = self.velocity_range_mm_s
            _positive("velocity range", lo)
            _positive("velocity range", hi)
            if lo > hi:
                raise CodecError(f"velocity range {lo}:{hi} is reversed")

    @property
    def velocities(self) -> tuple[float, float]:
        """(v_min, v_max) of the scene in mm/s."""
        if self.velocity_range_mm_s is None:
            return (self.velocity_mm_s, self.velocity_mm_s)
        return (float(self.velocity_range_mm_s[0]), float(self.velocity_range_mm_s[1]))

    @property
    def quantizer_kind(self) -> str:
        """Quantizer used: raw, paper, midtread or log."""
        if self.method in ("none", "threshold"):
            return "raw"
        if self.method == "perceptual":
            return "perceptual"
        return "log" if self.method.endswith("log") else self.quantizer

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # flat: no deep copy
        if d["velocity_range_mm_s"] is not None:
            d["velocity_range_mm_s"] = list(d["velocity_range_mm_s"])
        return d


def _check_dc_and_range(method: str, detrend: str, log_range_db: float | None) -> None:
    """``detrend`` is one of :data:`DETRENDS`; a log range only for log methods, > 0 dB."""
    if detrend not in DETRENDS:
        raise CodecError(f"unknown detrend {detrend!r} (choose from {', '.join(DETRENDS)})")
    if log_range_db is None:
        return
    if not method.endswith("log"):
        raise CodecError(f"method {method} takes no --log-range (only the log quantizer)")
    _positive("log range", log_range_db)


def _positive(what: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise CodecError(f"{what} must be a positive finite number, got {value!r}")


def paper_ratio(params: CodecParams, n: int, m: int, k: int | None = None) -> float | None:
    """Data size in the paper's accounting, relative to the K in-band components of 16 bits
    (K = N without a band limit, the paper's case).

    Quantization to L levels costs log2(L) bits per component (log2(L)/16 of the original);
    truncation keeps M of the K components. Combinations multiply. Every method counts
    against the same K, so that the band limit, which is no method's saving, credits none of
    them (the scientific audit: truncation was counted against N, the quantizers against K,
    so that under the 1 kHz band threshold b0 = 0 came out at 0.3 % beside L = 14's 23.8 %).
    """
    if params.method == "perceptual":
        return None  # no fixed bits per component to count
    ratio = 1.0
    if params.method.startswith("threshold"):
        ratio *= m / (n if k is None else k)
    if params.levels is not None:
        ratio *= math.log2(params.levels) / 16.0
    return ratio


@dataclass(frozen=True)
class CompressionStats:
    """Sizes of one compression. All ratios are compressed / original (0..1 is smaller)."""

    original_bytes: int
    compressed_bytes: int
    ratio: float
    ratio_in_band: float
    paper_ratio: float | None
    kept_components: int
    dropped_components: int
    nonzero_components: int
    total_components: int
    header_bytes: int
    zeromap_bytes: int
    payload_bytes: int
    bits_per_component: float
    entropy_coder: str = "raw"
    side_bytes: int = 0
    index_entropy_bits: float = 0.0
    entropy_bound_bytes: float = 0.0
    entropy_vs_bound: float | None = None

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, eq=False)
class Encoded:
    """Result of :func:`encode`: the ``.vtc`` bytes and what the decoder will reproduce.

    ``spectrum`` (the K quantized components that :func:`decode` reproduces bit for bit) and
    ``stats`` (the honest sizes) are computed on first access: encoding itself needs only
    the file.
    """

    data: bytes
    header: Header
    params: CodecParams
    side: pq.Side | None = None  # the perceptual quantizer's envelope and step table
    stage: Any = field(default=None, repr=False)  # what the stats are computed from
    trend: Trend = field(default_factory=Trend)  # the removed part, stored exactly

    @cached_property
    def spectrum(self) -> NDArray[np.float64]:
        st = self.stage
        spectrum = spectrum_of(self.header, st.mask, st.stored, st.selector)
        if self.header.quantizer == "perceptual":
            spectrum[0] = self.header.base  # the mean, stored exactly
        return spectrum

    @cached_property
    def stats(self) -> CompressionStats:
        h = self.header
        return _stats(self.params, h.n, h.k, self.stage.m, self.data, self.stage)


def encode(texture: Texture, params: CodecParams, spectra: TextureSpectra | None = None) -> Encoded:
    """Encode ``texture`` with ``params``; see the module docstring for the pipeline.

    Steps 0-3 go through a :class:`~experiment.codec.spectra.TextureSpectra`: ``spectra``,
    one of this texture shared by many encodings (what does not depend on the level is then
    computed once: the trend, the transform, the amplitude spectrum, log quantization's
    stored components and recurring zero maps), or else a one-off. The same numbers, the
    same bytes.

    Returns
    -------
    Encoded
        ``.data`` is the ``.vtc`` file; ``.spectrum`` the K quantized components that
        :func:`decode` reproduces bit for bit; ``.stats`` the honest sizes.
    """
    k = band_limit(texture, params)
    shared = spectra is not None and spectra.texture is texture
    memo = spectra if spectra is not None and shared else TextureSpectra(texture)  # or a one-off
    trend = memo.trend(params.detrend)
    log_range: float | None = None
    if params.method == "perceptual":
        ac_texture = replace(texture, values=remove_trend(texture.values, trend))
        stage = _perceptual_stage(ac_texture, params, k)
        # the step table is in the file; the (informative) name only for a non-default curve
        curve_name = "" if params.curve == DEFAULT_CURVE else params.curve
    else:
        c = memo.spectrum(params.detrend, k)
        if not memo.derived(("finite", params.detrend, k), lambda: _finite(c)):
            raise CodecError("spectrum overflows float64 (input magnitude too large)")
        if params.method == "log":  # the same stored components at every L
            key = ("log", params.detrend, k, params.log_range_db)
            mask, curve_name, every, log_range, stored = memo.derived(
                key, lambda: _stored(texture, c, params)
            )
            mask = mask.copy()
        else:
            db = (
                memo.amplitude_db(params.detrend, k)
                if params.method.startswith("threshold")
                else None
            )
            mask, curve_name, every, log_range, stored = _stored(texture, c, params, db)
        # a one-off memo keeps no zero maps: no other encoding would ask for them
        stage = _entropy_stage(stored, mask, params, memo.zeromaps if shared else None)
    header = _header(texture, params, k, stage, curve_name, trend, log_range)
    side = stage.side.to_bytes() if stage.side is not None else b""
    data = pack(header, stage.zblock, stage.sym_block, side)
    return Encoded(
        data=data, header=header, params=params, side=stage.side, stage=stage, trend=trend
    )


def _finite(c: NDArray[np.float64]) -> bool:
    return bool(np.isfinite(c).all())


def _stored(texture: Texture, c: NDArray[np.float64], params: CodecParams, db: Any = None) -> tuple:
    """:func:`_stored_mask`'s four results and the stored components themselves."""
    mask, curve_name, every, log_range = _stored_mask(texture, c, params, db)
    # gathered by position: NumPy's boolean gather is slow on a scattered mask (entropy._fill)
    return mask, curve_name, every, log_range, c if every else c[np.flatnonzero(mask)]


def _stored_mask(
    texture: Texture, c: NDArray[np.float64], params: CodecParams, db: NDArray | None = None
) -> tuple[NDArray[np.bool_], str, bool, float | None]:
    """Steps 3-4 of the pipeline: which in-band components are stored, the curve's name,
    whether every component is (so that the caller need not gather them), and the log
    quantizer's range R in dB (None without the log quantizer). ``db``: the components'
    amplitudes in dB (:meth:`~experiment.codec.spectra.TextureSpectra.amplitude_db`), which
    the threshold methods need.

    Threshold methods keep the supra-threshold components (and always the mean); log
    quantization also drops exact zeros, the round-off floor, which have no log level, and
    every value more than R dB below its sign's maximum (:func:`log_floor`).
    """
    k = c.size
    curve_name = ""
    thr = None
    if params.method.startswith("threshold"):
        curve_name = params.curve
        assert params.shift_db is not None  # CodecParams requires b0 for threshold methods
        thr = scene_threshold_db(texture, k, params) + params.shift_db
        assert db is not None and db.size == c.size  # the caller's amplitude_db(detrend, K)
        mask = db >= thr  # supra_threshold(c, N, thr), from the amplitudes already in dB
        mask[0] = True  # the mean is not a vibration: never truncated
    else:
        mask = np.ones(k, dtype=bool)
        if params.quantizer_kind != "log":
            return mask, curve_name, True, None
    if params.quantizer_kind != "log":
        return mask, curve_name, False, None
    # Exact zeros travel in the zero map (log 0 has no level), and so do components at
    # the round-off floor of the float64 DCT, 16 eps ||x||_2: their sign and magnitude
    # are noise, and on a log scale they would stretch the level range by decades.
    floor = LOG_FLOOR_EPS * np.finfo(np.float64).eps * dctmod.root_sum_squares(c)
    mask &= np.abs(c) > floor
    log_range = log_range_db(c, mask, texture.n, params, thr)
    pos = np.flatnonzero(mask)  # mask[mask] = within(c[mask]), by position (as _stored)
    mask[pos] = within_log_range(c[pos], log_range)
    return mask, curve_name, False, log_range


@dataclass(frozen=True, eq=False)
class _Stage:
    """Output of the quantization and lossless stages (steps 4-5).

    What only the statistics and the encoder's spectrum need (the stored values as the
    decoder reproduces them, and the K H0 bound) is computed on first use.
    """

    qp: QuantParams
    entropy: str  # "raw", "huffman", "rans" or "fixed"
    zkind: str  # zero-map encoding
    zblock: bytes  # zero-map section
    sym_block: bytes  # symbol section
    mask: NDArray[np.bool_]  # which of the K components the zero map stores
    m: int  # how many it stores
    fill: int  # the header's fill field (0 or level + 1)
    fill2: int = 0  # the header's fill2 field (0 or level + 1)
    selector: NDArray[np.bool_] | None = None  # fill2: which unlisted positions take fill2
    side: pq.Side | None = None
    stored_fn: Any = field(default=None, repr=False)  # () -> the M stored values
    bound_fn: Any = field(default=None, repr=False)  # () -> K H0 in bits

    @cached_property
    def stored(self) -> NDArray[np.float64]:
        """The M stored values as the decoder reproduces them."""
        return self.stored_fn()

    @cached_property
    def bound_bits(self) -> float:
        """K H0 of the quantizer's K in-band outputs (0 for raw spectra)."""
        return self.bound_fn() if self.bound_fn is not None else 0.0


def _entropy_stage(
    values: NDArray[np.float64], mask: NDArray[np.bool_], params: CodecParams, zeromaps: Any = None
) -> _Stage:
    """Quantize the stored ``values`` and code them and their zero map (steps 4-5)."""
    qkind = params.quantizer_kind
    if qkind == "raw":
        zkind, zblock = zeromap_block(mask)
        qp = QuantParams("raw", 0)
        raw = values.astype("<f8").tobytes()
        return _Stage(qp, "raw", zkind, zblock, raw, mask, values.size, 0, stored_fn=lambda: values)
    levels = int(params.levels or 0)
    idx, qp = quantize(values, levels, qkind, checked=True)
    zero_level = None
    if qkind == "midtread" and qp.step > 0 and 0 <= -round(qp.base / qp.step) < levels:
        zero_level = -round(qp.base / qp.step)
    paper_fill = qkind == "paper" and qp.step > 0 and mask.size >= _FILL_MIN_SYMBOLS
    counts = np.bincount(idx, minlength=levels)  # for the coder and the entropy bound
    coded = code_indices(
        idx,
        mask,
        levels,
        params.entropy,
        zero_level=zero_level,
        dominant_nonzero=paper_fill,
        counts=counts,
        zeromaps=zeromaps,
    )
    stored_idx = coded.idx
    return _Stage(
        qp,
        coded.entropy,
        coded.zkind,
        coded.zblock,
        coded.sym_block,
        coded.mask,
        int(stored_idx.size),
        coded.fill,
        coded.fill2,
        coded.selector,
        stored_fn=lambda: dequantize(stored_idx, qp),
        bound_fn=lambda: stream_entropy_bits(idx, mask, levels, counts),
    )


#: The paper's mid-rise fill levels are only tried for at least this many components (the
#: full band); below it the saving is at most a few dozen bytes.
_FILL_MIN_SYMBOLS = 1024


def _scene_rate_hz(texture: Texture, params: CodecParams) -> float:
    """Samples per second of the texture as played: fs, or v / dx at the scene velocity."""
    if texture.kind == "time":
        return float(texture.rate_hz or 0.0)
    return 1000.0 * params.velocity_mm_s / float(texture.dx_um or 1.0)


#: Largest (and reciprocal of the smallest) spectrum magnitude the perceptual method takes.
_PERCEPTUAL_MAX = 1e150


def _perceptual_stage(texture: Texture, params: CodecParams, k: int) -> _Stage:
    """Steps 3-5 of the perceptual method (:mod:`experiment.codec.perceptual`)."""
    n = texture.n
    block, gains = pq.envelope_for(texture.values, _scene_rate_hz(texture, params))
    c = dctmod.dct(texture.values / pq.gain(gains, block, n) if gains.size else texture.values)
    c = c[:k]
    if not np.all(np.isfinite(c)):
        raise CodecError("spectrum overflows float64 (input magnitude too large)")
    top = float(np.max(np.abs(c))) if c.size else 0.0
    if top > _PERCEPTUAL_MAX or 0.0 < top < 1.0 / _PERCEPTUAL_MAX:
        # its band energies are sums of squares: out of float64's range they overflow or
        # lose their digits, and the decoder could not reproduce the encoder's steps
        raise CodecError(
            f"method perceptual: the spectrum's largest magnitude {top:.3g} is outside "
            f"{1.0 / _PERCEPTUAL_MAX:g}..{_PERCEPTUAL_MAX:g} (its band energies are squares); "
            "give the texture in a unit that brings it into range"
        )
    # the steps follow only the curve's shape over frequency (T - T_min); a time signal
    # without a physical unit takes the curve as it stands, as a displacement
    shaped = texture.kind == "profile" or texture.unit in units.PHYSICAL_UNITS
    thr = scene_threshold_db(texture if shaped else replace(texture, unit="um"), k, params)
    sigma = pq.sigma(c, n)
    floor = LOG_FLOOR_EPS * np.finfo(np.float64).eps * dctmod.root_sum_squares(c, n)
    # a constant signal (its AC part at the round-off floor): every step above its components
    assert params.step is not None  # CodecParams requires a step for the perceptual method
    delta = float(params.step) * sigma if sigma > floor else 1.0 + abs(float(c[0]))
    # the bands' energy is kept where the level can be felt against the curve (a unit)
    plan = pq.plan(c, delta, pq.step_codes(thr, k), block, gains, energy=shaped)
    kc = plan.q.size  # components K_c..K-1 are zero: not coded (the side section says K_c)
    z = pq.zigzag(plan.q)
    levels = max(2, int(z.max()) + 1)
    coded = geometric.code(z, levels, params.entropy)  # short streams: no tables
    qp = QuantParams("perceptual", levels, base=float(c[0]), step=delta)
    listed, listed_mask = coded.idx, np.zeros(k, dtype=bool)
    listed_mask[:kc] = coded.mask
    return _Stage(
        qp,
        coded.entropy,
        coded.zkind,
        coded.zblock,
        coded.sym_block,
        listed_mask,
        int(listed.size),
        coded.fill,
        side=plan.side,
        stored_fn=lambda: pq.dequantize(pq.unzigzag(listed), plan.steps[coded.mask]),
        bound_fn=lambda: stream_entropy_bits(np.pad(z, (0, k - kc)), np.ones(k, bool), levels),
    )


def _header(
    texture: Texture,
    params: CodecParams,
    k: int,
    stage: _Stage,
    curve_name: str,
    trend: Trend,
    log_range_db: float | None,
) -> Header:
    """The ``.vtc`` header of an encoding, the removed trend and the log range included."""
    v_min, v_max = params.velocities
    qp = stage.qp
    return Header(
        kind=texture.kind,
        method=params.method,
        quantizer=params.quantizer_kind,
        entropy=stage.entropy,
        zeromap=stage.zkind,
        n=texture.n,
        k=k,
        m=stage.m,
        levels=qp.levels if params.method == "perceptual" else (params.levels or 0),
        n_neg=qp.n_neg,
        spacing=texture.dx if texture.kind == "profile" else texture.fs,
        velocity_mm_s=float(params.velocity_mm_s),
        v_min_mm_s=v_min,
        v_max_mm_s=v_max,
        shift_db=float("nan") if params.shift_db is None else float(params.shift_db),
        skin_limit_hz=0.0 if params.skin_limit_hz is None else float(params.skin_limit_hz),
        refresh_hz=float(params.refresh_hz),
        base=qp.base,
        step=qp.step,
        base2=qp.base2,
        step2=qp.step2,
        curve=curve_name,
        unit=texture.unit,
        fill=stage.fill,
        fill2=stage.fill2,
        detrend=trend.kind,
        offset=trend.offset,
        slope=trend.slope,
        log_range_db=math.nan if log_range_db is None else float(log_range_db),
        version=written_version(params.quantizer_kind),  # the file's: decode_parts gives it
    )


def _nonzero(stage: _Stage, k: int) -> int:
    """Non-zero components of the decoded spectrum, without building it."""
    stored = int(np.count_nonzero(stage.stored))
    unlisted = k - stage.m
    if stage.fill == 0 or not unlisted:
        return stored
    if not stage.fill2:
        return stored + unlisted  # a non-zero fill level (a zero one is written as fill 0)
    assert stage.selector is not None  # a fill2 stage has its selector
    second = int(np.count_nonzero(stage.selector))
    zero2 = float(dequantize(np.array([stage.fill2 - 1]), stage.qp)[0]) == 0.0
    return stored + unlisted - (second if zero2 else 0)


def _stats(
    params: CodecParams,
    n: int,
    k: int,
    m: int,
    data: bytes,
    stage: _Stage,
) -> CompressionStats:
    """Honest sizes of an encoding: the whole file against N 16-bit samples (and K)."""
    total = len(data)
    payload = len(stage.sym_block)
    zbytes = len(stage.zblock)
    side = len(stage.side.to_bytes()) if stage.side is not None else 0
    bound = stage.bound_bits / 8.0
    return CompressionStats(
        original_bytes=2 * n,
        compressed_bytes=total,
        ratio=total / (2 * n),
        ratio_in_band=total / (2 * k),
        paper_ratio=paper_ratio(params, n, m, k),
        kept_components=k,
        dropped_components=n - k,
        nonzero_components=_nonzero(stage, k),
        total_components=n,
        header_bytes=total - payload - zbytes,
        zeromap_bytes=zbytes,
        payload_bytes=payload,
        bits_per_component=8.0 * (payload + zbytes) / k,
        entropy_coder=stage.entropy,
        side_bytes=side,
        index_entropy_bits=stage.bound_bits / k if k else 0.0,
        entropy_bound_bytes=bound,
        entropy_vs_bound=(payload + zbytes) / bound if bound > 0 else None,
    )


@dataclass(frozen=True)
class Report:
    """Everything ``vibrotex compress --json`` prints."""

    encoded: Encoded
    errors: ErrorStats
    extra: dict = field(default_factory=dict)
    decoded: Texture | None = None
    quality: Any = None  # metrics.Quality, when asked for

    def as_dict(self) -> dict:
        s = self.encoded.stats.as_dict()
        e = self.errors.as_dict()
        q = self.quality.as_dict() if self.quality is not None else {}
        removed = self.encoded.trend.as_dict()
        params = self.encoded.params.as_dict()
        return {**s, **e, **q, "removed": removed, "params": params, **self.extra}


def compress(texture: Texture, params: CodecParams, *, quality: bool = False) -> Report:
    """Encode, decode back and measure: what the CLI and the benchmarks report.

    ``quality`` adds ST-SIM and SPQI of the decoded signal (:mod:`experiment.codec.metrics`;
    ``None`` values where the optional extra is missing or the signal is too short).
    """
    enc = encode(texture, params)
    dec = decode(enc.data, max_expansion=None)  # just encoded here: no bound to apply
    if not np.array_equal(dec.spectrum, enc.spectrum):  # pragma: no cover - a codec bug
        raise CodecError("internal error: decoded spectrum differs from the encoder's")
    q = None
    if quality:
        from experiment.codec.metrics import objective_quality

        q = objective_quality(texture, dec.texture, params.velocity_mm_s)
    return Report(
        encoded=enc,
        errors=evaluate(texture, enc, dec.texture),
        decoded=dec.texture,
        quality=q,
    )
