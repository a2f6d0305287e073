"""A perceptual quantizer beyond the paper: threshold-shaped, time-adaptive dead-zone steps.

The paper's quantizers spend the same precision on every component. This one follows the
idea of JPEG's quantization matrix, which the seed paper cites: the step of each component
grows where the skin is less sensitive, and with the local level of the signal (Weber's
law), and the step table travels in the file.

Envelope (time-local Weber law)
    The signal is cut into blocks of ``ENVELOPE_S`` (50 ms) at the scene's sampling rate;
    block j has RMS r_j. Its gain code is e_j = round(8 gamma log2(r_j / median r)), clipped
    to int8 (1/8 octave units, gamma = ``GAMMA``), and the gain g(t) = 2^(e(t) / 8) with
    e(t) linear between block centres (constant beyond the first and last). The codec
    transforms u = x / g, so that quantization noise, white in u, follows the signal's
    level in time: quiet passages keep their detail, loud ones hide more noise.
Step table (frequency: the threshold curve)
    The in-band components are grouped in half-octave bands (:func:`band_edges`, integer
    arithmetic, so encoder and decoder agree exactly). Band b gets the code
    s_b = round(4 alpha (T(f_b) - T_min)) (quarter-dB units, u8), T the detection threshold
    at the band's centre frequency f_b in the scene and T_min its minimum over the band
    limit, and the multiplier W_b = 10^(s_b / 80): the step follows the threshold curve
    with the exponent alpha = ``ALPHA`` (alpha = 1 would shape the noise exactly like the
    curve; alpha = 0 is a flat step).
Dead-zone mid-tread quantization
    Delta = w sigma_u, the relative step w (``CodecParams.step``, a Weber fraction) times
    sigma_u = sqrt(sum_{k>=1} C_k^2 / N), the RMS of u without its mean;
    q_k = sign(C_k) floor(|C_k| / (Delta W_k) + 1 - theta), theta = ``DEAD_ZONE`` (0.6: a
    dead zone of 1.2 steps around zero, wider than rounding's 1.0). The mean C_0 is stored
    exactly (header ``base``) and never quantized. Symbols are the zig-zag map of q (0, -1,
    1, -2, ... to 0, 1, 2, 3, ...), coded by :mod:`experiment.codec.entropy` (rANS, the
    fixed-length code or Huffman, with the dead zone in the stream or as a zero map) or, a
    short stream, by :mod:`experiment.codec.geometric` (a two-parameter model a band),
    whichever is smallest.
Coded length (v4)
    Only the components up to the last non-zero index, K_c = max{k : q_k != 0} + 1, are
    coded; K_c..K-1 are 0. On a short texture over the full band (K = N = 20,000) a coarse
    step leaves a few hundred components below 1 kHz: a zero map or a stream of K_c symbols
    instead of K is most of the file saved (``docs/explanation/codec-limits.md``).
Energy per band (v4)
    With E_b and E'_b the energies sum C_k^2 of band b's components k >= 1 in the original
    and in q Delta W_k, the code e_b = round(8 log2(E_b / E'_b)) in -8..7 (0 where either
    is 0), and C'_k = q_k Delta W_k G_b with G_b = 2^(e_b / 16): the decoder gives each band
    the original's energy within 1/32 octave in amplitude (the dead zone and the grid take
    energy away, and the skin feels a band's energy against its Weber fraction; the
    energy-preservation principle of the CELT layer of Opus, RFC 6716). Only for a signal
    in a physical unit (a profile, or a time signal the threshold curve can be placed
    against): on the unitless real recording it costs ST-SIM, whose goal binds there.

The constants were chosen by measurement on the real recording (ST-SIM at 8 kHz, band limit
none; ``benchmarks/bench_ratequality.py``): alpha in [0.2, 0.3], gamma in [0.5, 0.75] and
theta in [0.6, 0.7] each give the smallest file at ST-SIM 0.95, about 15 % below a flat step
without envelope.

Side section layout (``.vtc`` v2-v4, the quantizer side section)::

    varint block length (samples), varint J (envelope blocks; 0 and block 0: no envelope,
    g = 1), J x int8 gain codes,
    (v4) varint K_c (1..K), then the energy table: u8 0 (none: G_b = 1), or 1 and the B
    codes e_b as signed 4-bit values, two a byte, high nibble first,
    then the step table of the B bands (B follows from K_c in v4, from K before): u8 mode 0
    and B x u8 codes, or mode 1, the first code (u8) and B - 1 signed 4-bit deltas packed
    two a byte, high nibble first. The bands of K_c are those of K below K_c (the last one
    cut at K_c), so the v4 table is the first B entries of K's. A signal of fewer than 8
    envelope blocks (a 20,000-sample profile played at 50 mm/s spans 4) has no envelope.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.codec.dct import root_sum_squares
from experiment.codec.rans import read_varints, varints
from experiment.errors import CodecError

__all__ = [
    "ALPHA",
    "DEAD_ZONE",
    "ENVELOPE_S",
    "GAMMA",
    "LAYOUT_VERSION",
    "MAX_INDEX",
    "Plan",
    "Side",
    "coded_length",
    "energy_codes",
    "plan",
    "band_edges",
    "envelope_codes",
    "gain",
    "gain_at",
    "step_codes",
    "multipliers",
    "quantize",
    "dequantize",
    "zigzag",
    "unzigzag",
]

#: Envelope block duration (s).
ENVELOPE_S = 0.05
#: Exponent of the envelope (1 = full Weber law in time, 0 = none).
GAMMA = 0.75
#: Exponent of the threshold curve in the step table.
ALPHA = 0.25
#: Dead-zone parameter theta: q = sign(C) floor(|C| / step + 1 - theta).
DEAD_ZONE = 0.6
#: Largest |q| (zig-zag symbols must stay below 65536 levels).
MAX_INDEX = 32767
_GAIN_STEPS_PER_OCTAVE = 8
_STEP_CODES_PER_DB = 4
_ENERGY_CODES_PER_OCTAVE = 16
#: The ``.vtc`` version whose side section holds K_c and the energy codes.
LAYOUT_VERSION = 4


@dataclass(frozen=True)
class Side:
    """The perceptual quantizer's side information (the file's quantizer side section).

    ``coded`` is K_c, the components the symbol section codes (those from K_c to K - 1 are
    0; None: all K, the layout of versions 2 and 3); ``steps`` holds the codes of the bands
    of K_c (of K without ``coded``) and ``energy`` their energy codes (None: no correction).
    """

    block: int  # envelope block length in samples
    gains: NDArray[np.int64]  # J int8 envelope codes
    steps: NDArray[np.int64]  # B u8 step codes of the half-octave bands
    coded: int | None = None  # K_c (version 4)
    energy: NDArray[np.int64] | None = None  # B energy codes in -8..7 (version 4)

    @property
    def has_envelope(self) -> bool:
        return self.gains.size > 0

    def to_bytes(self) -> bytes:
        parts = [
            varints(np.array([self.block, self.gains.size])),
            self.gains.astype(np.int8).tobytes(),
        ]
        if self.coded is not None:
            parts += [varints(np.array([self.coded])), _pack_energy(self.energy)]
        return b"".join([*parts, _pack_steps(self.steps)])

    @classmethod
    def from_bytes(cls, buf: memoryview, n: int, k: int, version: int = LAYOUT_VERSION) -> Side:
        """Parse and check the side section of an N-sample signal with K in-band components
        (``version``: the file's; before :data:`LAYOUT_VERSION` without K_c and energy codes)."""
        (block, count), off = read_varints(buf, 0, 2)
        if count == 0:
            if block != 0:
                raise CodecError("perceptual side section: block length without an envelope")
        elif not 1 <= block <= n or count != -(-n // block):
            raise CodecError(f"perceptual envelope of {count} blocks of {block} for N={n}")
        if off + count > len(buf):
            raise CodecError("truncated perceptual envelope")
        gains = np.frombuffer(buf, np.int8, count=count, offset=off).astype(np.int64)
        off += count
        if version < LAYOUT_VERSION:
            steps = _unpack_steps(buf, off, band_edges(k).size - 1)
            return cls(block=int(block), gains=gains, steps=steps)
        (coded,), off = read_varints(buf, off, 1)
        if not 1 <= coded <= k:
            raise CodecError(f"perceptual quantizer codes {coded} of K={k} components")
        bands = band_edges(int(coded)).size - 1
        energy, off = _unpack_energy(buf, off, bands)
        steps = _unpack_steps(buf, off, bands)
        return cls(block=int(block), gains=gains, steps=steps, coded=int(coded), energy=energy)


def _pack_energy(energy: NDArray[np.int64] | None) -> bytes:
    """The energy table: u8 0 (none), or 1 and the B codes as signed 4-bit values, two a
    byte, high nibble first."""
    if energy is None or not energy.any():
        return bytes([0])
    return bytes([1]) + _nibbles(energy)


def _unpack_energy(buf: memoryview, off: int, bands: int) -> tuple[NDArray[np.int64] | None, int]:
    """Inverse of :func:`_pack_energy`: the codes (None for none) and the offset after them."""
    if off >= len(buf) or buf[off] > 1:
        raise CodecError("perceptual energy table missing or of an unknown kind")
    if buf[off] == 0:
        return None, off + 1
    nbytes = (bands + 1) // 2
    if off + 1 + nbytes > len(buf):
        raise CodecError("truncated perceptual energy table")
    return _read_nibbles(buf, off + 1, bands), off + 1 + nbytes


def _nibbles(values: NDArray[np.int64]) -> bytes:
    """Signed 4-bit values (-8..7), two a byte, high nibble first, the last padded with 0."""
    nib = (values & 0xF).astype(np.uint8)
    if nib.size % 2:
        nib = np.append(nib, np.uint8(0))
    return ((nib[0::2] << 4) | nib[1::2]).tobytes()


def _read_nibbles(buf: memoryview, off: int, count: int) -> NDArray[np.int64]:
    """Inverse of :func:`_nibbles`: ``count`` signed values from ``off``."""
    nbytes = (count + 1) // 2
    packed = np.frombuffer(buf, np.uint8, count=nbytes, offset=off)
    nib = np.empty(2 * nbytes, np.int64)
    nib[0::2], nib[1::2] = packed >> 4, packed & 0xF
    return np.where(nib >= 8, nib - 16, nib)[:count]


def _pack_steps(steps: NDArray[np.int64]) -> bytes:
    """The step table: mode 1 (the first code, then 4-bit signed deltas, two a byte, high
    nibble first) when every delta lies in -8..7, else mode 0 (one u8 a band)."""
    d = np.diff(steps)
    if d.size == 0 or np.any(d < -8) or np.any(d > 7):
        return bytes([0]) + steps.astype(np.uint8).tobytes()
    return bytes([1, int(steps[0])]) + _nibbles(d)


def _unpack_steps(buf: memoryview, off: int, bands: int) -> NDArray[np.int64]:
    """Inverse of :func:`_pack_steps`; the table must fill the rest of the section."""
    if off >= len(buf):
        raise CodecError("perceptual step table missing")
    mode = buf[off]
    if mode == 0:
        if off + 1 + bands != len(buf):
            raise CodecError(f"perceptual step table does not hold {bands} bands")
        return np.frombuffer(buf, np.uint8, count=bands, offset=off + 1).astype(np.int64)
    nbytes = (bands - 1 + 1) // 2
    if mode != 1 or bands < 2 or off + 2 + nbytes != len(buf):
        raise CodecError(f"perceptual step table does not hold {bands} bands")
    d = _read_nibbles(buf, off + 2, bands - 1)
    steps = np.concatenate([[buf[off + 1]], d]).cumsum()
    if steps.min() < 0 or steps.max() > 255:
        raise CodecError("perceptual step table outside 0..255")
    return steps


def band_edges(k: int) -> NDArray[np.int64]:
    """Half-octave band edges over components 0..K-1: 0, 4, then e' = max(e + 1, 181 e // 128)
    (181/128 ~ sqrt 2), the last edge K. Integer arithmetic: both ends of the codec agree.
    Remembered per K (read-only: an encoding asks for the same edges several times)."""
    return _band_edges(int(k))


@functools.lru_cache(maxsize=256)
def band_widths(k: int) -> NDArray[np.int64]:
    """The number of components in each band of :func:`band_edges` (read-only, remembered)."""
    out = np.diff(band_edges(k))
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=256)
def _band_edges(k: int) -> NDArray[np.int64]:
    edges = [0]
    e = min(4, k)
    while e < k:
        edges.append(e)
        e = max(e + 1, (181 * e) // 128)
    edges.append(k)
    out = np.array(edges, dtype=np.int64)
    out.flags.writeable = False
    return out


#: A signal of fewer envelope blocks than this has no envelope (g = 1): too short to vary.
MIN_ENVELOPE_BLOCKS = 8


def envelope_for(x: NDArray[np.float64], rate_hz: float) -> tuple[int, NDArray[np.int64]]:
    """(block, gain codes) of a signal, or (0, no codes) when it gets no envelope: fewer than
    ``MIN_ENVELOPE_BLOCKS`` blocks, or every code 0."""
    block = envelope_block(x.size, rate_hz)
    if -(-x.size // block) < MIN_ENVELOPE_BLOCKS:
        return 0, np.zeros(0, np.int64)
    codes = envelope_codes(x, block)
    if not codes.any():
        return 0, np.zeros(0, np.int64)
    return block, codes


def envelope_block(n: int, rate_hz: float) -> int:
    """Envelope block length: ``ENVELOPE_S`` at ``rate_hz`` samples per second, within 1..N."""
    return int(min(n, max(1, round(ENVELOPE_S * rate_hz))))


def envelope_codes(x: NDArray[np.float64], block: int, gamma: float = GAMMA) -> NDArray[np.int64]:
    """Gain codes e_j = round(8 gamma log2(r_j / median r)) of the blocks of ``x``, in int8.

    Blocks of zero RMS take the lowest non-zero level (a signal of zeros: all 0).
    """
    n = x.size
    count = -(-n // block)
    pad = np.zeros(count * block)
    pad[:n] = x - float(np.mean(x))
    sums = np.sum(pad.reshape(count, block) ** 2, axis=1)
    sizes = np.full(count, float(block))
    sizes[-1] = n - (count - 1) * block
    rms = np.sqrt(sums / sizes)
    positive = rms[rms > 0]
    if positive.size == 0:
        return np.zeros(count, np.int64)
    ref = float(np.median(positive))
    rms = np.maximum(rms, float(positive.min()))
    codes = np.round(_GAIN_STEPS_PER_OCTAVE * gamma * np.log2(rms / ref))
    return np.clip(codes, -127, 127).astype(np.int64)


def gain_at(codes: NDArray[np.int64], block: int, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """g(t) = 2^(e(t)/8) at fractional sample positions ``t`` (e linear between centres)."""
    centres = (np.arange(codes.size) + 0.5) * block - 0.5
    e = np.interp(t, centres, codes.astype(np.float64))
    return np.exp2(e / _GAIN_STEPS_PER_OCTAVE)


def gain(codes: NDArray[np.int64], block: int, n: int) -> NDArray[np.float64]:
    """g at the N samples of the signal (1 without an envelope)."""
    if codes.size == 0:
        return np.ones(n)
    return gain_at(codes, block, np.arange(n, dtype=np.float64))


def step_codes(
    threshold_db: NDArray[np.float64], k: int, alpha: float = ALPHA
) -> NDArray[np.int64]:
    """Step codes s_b = round(4 alpha (T_b - T_min)) of the half-octave bands, in u8.

    ``threshold_db`` holds T(f_k) of components 0..K-1; T_b is its value at the band's centre
    component (k = 0 counts at the lowest frequency of the curve).
    """
    edges = band_edges(k)
    centre = (edges[:-1] + edges[1:] - 1) // 2
    t = threshold_db[centre]
    codes = np.round(_STEP_CODES_PER_DB * alpha * (t - float(t.min())))
    return np.clip(codes, 0, 255).astype(np.int64)


def multipliers(
    steps: NDArray[np.int64], k: int, energy: NDArray[np.int64] | None = None
) -> NDArray[np.float64]:
    """W_k = 10^(s_b / 80) of every component 0..K-1 from the band codes, times the band's
    energy correction G_b = 2^(e_b / 16) where there are energy codes."""
    w = np.power(10.0, steps.astype(np.float64) / (20.0 * _STEP_CODES_PER_DB))
    if energy is not None:
        w = w * np.exp2(energy.astype(np.float64) / _ENERGY_CODES_PER_OCTAVE)
    return np.repeat(w, band_widths(k))


def coded_length(q: NDArray[np.int64]) -> int:
    """K_c: one past the last non-zero index (at least 1, the mean)."""
    nz = np.flatnonzero(q)
    return int(nz[-1]) + 1 if nz.size else 1


def energy_codes(c: NDArray[np.float64], rec: NDArray[np.float64], kc: int) -> NDArray[np.int64]:
    """Energy codes e_b = round(8 log2(E_b / E'_b)), clipped to -8..7, of the bands of K_c.

    E_b and E'_b are the energies sum C_k^2 of the original and of the dequantized
    components k >= 1 of band b; e_b = 0 where either is 0 (a band the dead zone empties
    has nothing to scale). The decoder scales the band by G_b = 2^(e_b / 16), so that its
    energy is the original's within a sixteenth of an octave in amplitude, as far as the
    clipping allows.
    """
    edges = band_edges(kc)
    e_orig = np.add.reduceat(np.concatenate([[0.0], c[1:kc] ** 2]), edges[:-1])
    e_rec = np.add.reduceat(np.concatenate([[0.0], rec[1:kc] ** 2]), edges[:-1])
    ok = (e_orig > 0) & (e_rec > 0)
    ratio = np.where(ok, e_orig, 1.0) / np.where(ok, e_rec, 1.0)
    codes = np.round(_ENERGY_CODES_PER_OCTAVE / 2.0 * np.log2(ratio))
    return np.clip(codes, -8, 7).astype(np.int64)


@dataclass(frozen=True)
class Plan:
    """The perceptual quantizer's output: side information, the K_c indices (q_0 = 0: the
    mean travels in the header) and the K_c reconstruction steps Delta W_k G_b."""

    side: Side
    q: NDArray[np.int64]
    steps: NDArray[np.float64]


def plan(
    c: NDArray[np.float64],
    delta: float,
    step_table: NDArray[np.int64],
    block: int = 0,
    envelope: NDArray[np.int64] | None = None,
    *,
    energy: bool = True,
) -> Plan:
    """Quantize the K components ``c`` of u = x / g with steps Delta W_k (``step_table``:
    the codes of the bands of K), keep the first K_c (:func:`coded_length`), and, with
    ``energy``, fit the bands' energy codes (:func:`energy_codes`) to what the decoder will
    reconstruct (without: no energy table, C' = q Delta W_k as before)."""
    k = c.size
    q = np.zeros(k, np.int64)
    q[1:] = quantize(c[1:], delta * multipliers(step_table, k)[1:])
    kc = coded_length(q)
    table = step_table[: band_edges(kc).size - 1]  # the bands of K_c: a prefix of K's
    rec = dequantize(q[:kc], delta * multipliers(table, kc))
    codes = energy_codes(c, rec, kc) if energy else None
    env = np.zeros(0, np.int64) if envelope is None else envelope
    side = Side(block=block, gains=env, steps=table, coded=kc, energy=codes)
    return Plan(side=side, q=q[:kc], steps=delta * multipliers(table, kc, codes))


def quantize(
    c: NDArray[np.float64], step: NDArray[np.float64], theta: float = DEAD_ZONE
) -> NDArray[np.int64]:
    """q = sign(C) floor(|C| / step + 1 - theta), per component (``step`` = Delta W_k)."""
    q = np.floor(np.abs(c) / step + (1.0 - theta))
    if q.size and float(q.max()) > MAX_INDEX:
        raise CodecError(
            f"perceptual step too small for this signal (index {int(q.max())} > {MAX_INDEX})"
        )
    return (np.sign(c) * q).astype(np.int64)


def dequantize(q: NDArray[np.int64], step: NDArray[np.float64]) -> NDArray[np.float64]:
    """C' = q step."""
    return q.astype(np.float64) * step


def zigzag(q: NDArray[np.int64]) -> NDArray[np.int64]:
    """0, -1, 1, -2, 2 ... to 0, 1, 2, 3, 4 ..."""
    return np.where(q < 0, -2 * q - 1, 2 * q)


def unzigzag(z: NDArray[np.int64]) -> NDArray[np.int64]:
    """Inverse of :func:`zigzag`."""
    return np.where(z & 1, -((z + 1) >> 1), z >> 1)


def sigma(c: NDArray[np.float64], n: int) -> float:
    """sigma_u = sqrt(sum_{k>=1} C_k^2 / N): the RMS of the signal without its mean."""
    return root_sum_squares(c[1:], n) if c.size > 1 else 0.0
