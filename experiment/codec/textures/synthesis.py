"""Synthetic, material-like height profiles: wood, sandpaper and leather (:func:`synthetic`).

They stand in for the measured profiles of Okamoto & Yamada (2013): Gaussian random surfaces
whose spectrum (:class:`MaterialModel`) has a self-affine background, broad peaks at the
material's characteristic spacings and the ISO 16610-21 roughness filter, scaled to the
material's RMS roughness.

References
----------
Okamoto, S. and Yamada, Y. "Lossy Data Compression of Vibrotactile Material-Like Textures."
IEEE Transactions on Haptics 6(1):69-80, 2013. Profiles of wood, sandpaper and fake leather,
10 mm at about 0.5 um, felt at a hand speed of 50 mm/s.

ISO 4287 (Ra, Rq), ISO 4288 (cut-off choice) and ISO 16610-21 (Gaussian profile filter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures import exact
from experiment.codec.textures.model import MAX_SAMPLES, Texture, is_real
from experiment.errors import InputError

__all__ = [
    "MATERIALS",
    "PAPER_VELOCITY_MM_S",
    "SYNTHETIC_NAMES",
    "MaterialModel",
    "SpectralPeak",
    "synthetic",
]


#: Hand velocity of the paper (mm/s): spatial frequency nu (1/mm) is felt at 50 nu Hz.
PAPER_VELOCITY_MM_S = 50.0
#: Gaussian profile-filter constant alpha = sqrt(ln 2 / pi) (ISO 16610-21).
_ISO_ALPHA = math.sqrt(math.log(2.0) / math.pi)


@dataclass(frozen=True)
class SpectralPeak:
    """A broad spectral peak: log-normal bump exp(-ln(nu/nu0)^2 / (2 s^2)), nu0 = 1/spacing.

    Parameters
    ----------
    spacing_mm : float
        Characteristic spacing (mm) of the structure; the bump's maximum is at 1/spacing.
    log_width : float
        s, the standard deviation of ln(nu); 0.3 is a full width at half maximum of about a
        factor 2 in frequency (one octave): broad, so the result is irregular, not a grating.
    weight : float
        Share of the variance (before the roughness filter) carried by this peak.
    """

    spacing_mm: float
    log_width: float
    weight: float

    @property
    def frequency_per_mm(self) -> float:
        """nu0 = 1 / spacing, in cycles per mm."""
        return 1.0 / self.spacing_mm

    def shape(self, nu: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit-variance PSD of the bump (integral over nu in (0, inf) equals 1)."""
        s, nu0 = self.log_width, self.frequency_per_mm
        out = np.zeros_like(nu)
        pos = nu > 0
        ln = exact.log(nu[pos] / nu0)
        out[pos] = exact.exp(-(ln * ln) / (2 * s * s))
        # integral of exp(-ln(nu/nu0)^2/(2 s^2)) d nu = nu0 s sqrt(2 pi) exp(s^2 / 2)
        return out / (nu0 * s * math.sqrt(2 * math.pi) * math.exp(s * s / 2))


@dataclass(frozen=True)
class MaterialModel:
    """Spectral model of a material-like surface profile (see :func:`synthetic`).

    The one-sided power spectral density in spatial frequency nu (cycles/mm) is

        P(nu) = G(nu)^2 [ w_b B(nu) + sum_i w_i L_i(nu) ],
        B(nu) = (1 + (nu/nu_c)^2)^(-(1+2H)/2) / I_B,
        G(nu) = 1 - exp(-pi (alpha lambda_c nu)^2),  alpha = sqrt(ln 2 / pi),

    a self-affine background (flat below the corner nu_c, then falling as nu^-(1+2H), the
    1-D spectrum of a self-affine surface with Hurst exponent H; I_B = nu_c sqrt(pi)
    Gamma(H) / (2 Gamma(H + 1/2)) normalises it to unit variance), log-normal peaks L_i at the
    material's characteristic spacings (:class:`SpectralPeak`), and the ISO 16610-21 Gaussian
    roughness filter G with cut-off lambda_c, which removes form and waviness as a
    profilometer's evaluation would. The profile is then scaled to RMS roughness ``rq_um``.

    Parameters
    ----------
    name, description : str
        Short name and one line saying what is modelled.
    rq_um : float
        Rq, the RMS roughness (um) the profile is scaled to, exactly.
    peaks : tuple of SpectralPeak
        The first one is the characteristic spacing reported by ``textures list``.
    corner_per_mm, hurst, background_weight : float
        nu_c, H and w_b of the background.
    cutoff_mm : float
        lambda_c of the roughness filter (2.5 mm, the ISO 4288 cut-off for Ra 2-10 um).
    basis : str
        Where the roughness figures come from (plausible modelled values, not measurements).
    """

    name: str
    description: str
    rq_um: float
    peaks: tuple[SpectralPeak, ...]
    corner_per_mm: float
    hurst: float
    background_weight: float
    cutoff_mm: float = 2.5
    basis: str = ""

    @property
    def ra_um(self) -> float:
        """Nominal Ra = sqrt(2/pi) Rq, exact in expectation for Gaussian heights."""
        return math.sqrt(2.0 / math.pi) * self.rq_um

    @property
    def spacing_mm(self) -> float:
        """Characteristic spacing (mm): that of the first (main) peak."""
        return self.peaks[0].spacing_mm

    @property
    def peak_frequency_hz(self) -> float:
        """Frequency (Hz) of the main peak at the paper's 50 mm/s."""
        return PAPER_VELOCITY_MM_S / self.spacing_mm

    def background(self, nu: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit-variance self-affine background B(nu)."""
        h, nuc = self.hurst, self.corner_per_mm
        norm = nuc * math.sqrt(math.pi) * math.gamma(h) / (2.0 * math.gamma(h + 0.5))
        u = np.asarray(nu, dtype=np.float64) / nuc
        power = -(1.0 + 2.0 * h) / 2.0
        return exact.power(1.0 + u * u, power) / norm

    def roughness_filter(self, nu: NDArray[np.float64]) -> NDArray[np.float64]:
        """Amplitude transmission G(nu) of the ISO 16610-21 Gaussian roughness filter."""
        a = _ISO_ALPHA * self.cutoff_mm * np.asarray(nu, dtype=np.float64)
        return 1.0 - exact.exp(-math.pi * (a * a))

    def psd(self, nu: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Relative one-sided PSD P(nu) at spatial frequencies ``nu`` (cycles/mm).

        Up to the final scaling to Rq, in um^2 mm per unit variance; P(0) = 0.
        """
        f = np.atleast_1d(np.asarray(nu, dtype=np.float64))
        total = self.background_weight * self.background(f)
        for peak in self.peaks:
            total = total + peak.weight * peak.shape(f)
        g = self.roughness_filter(f)
        return total * (g * g)


_BASIS = "Plausible modelled values, not measurements (no profilometer data ships with vibrotex). "

#: The three materials of Okamoto & Yamada (2013): wood, sandpaper and fake leather.
MATERIALS: dict[str, MaterialModel] = {
    "wood": MaterialModel(
        name="wood",
        description="sanded hardwood: pores and grain at ~0.5 mm, fine fibres at ~80 um",
        rq_um=5.0,
        peaks=(SpectralPeak(0.5, 0.35, 0.60), SpectralPeak(0.08, 0.30, 0.08)),
        corner_per_mm=1.0,
        hurst=0.8,
        background_weight=0.32,
        basis=_BASIS + "Sanded hardwood is commonly reported with Ra of a few um (about 3-7 um "
        "after P120-P180 sanding); Rq = 5 um, Ra = 4.0 um. Vessel pores and grain give "
        "structure at 0.2-1 mm; fibres and sanding scratches tens of um across.",
    ),
    "sandpaper": MaterialModel(
        name="sandpaper",
        description="P120-P180 abrasive paper: grits at ~0.15 mm, sharp-edged (slow roll-off)",
        rq_um=20.0,
        peaks=(SpectralPeak(0.15, 0.30, 0.70),),
        corner_per_mm=4.0,
        hurst=0.5,
        background_weight=0.30,
        basis=_BASIS + "FEPA P-grade mean grain sizes are about 125 um (P120) to 82 um (P180); "
        "grit tips spaced ~0.1-0.2 mm; such papers are commonly quoted at Ra ~ 10-25 um; "
        "Rq = 20 um, Ra = 16 um. Sharp grains: a shallow self-affine roll-off (H = 0.5) "
        "keeps fine-scale energy.",
    ),
    "leather": MaterialModel(
        name="leather",
        description="embossed synthetic leather: pebble cells ~0.75 mm, smooth fine scale",
        rq_um=10.0,
        peaks=(SpectralPeak(0.75, 0.40, 0.70),),
        corner_per_mm=0.8,
        hurst=1.0,
        background_weight=0.30,
        basis=_BASIS + "Embossed PU/PVC fake leather has pebble-grain cells of about 0.5-1 mm "
        "and a smooth coated surface between them; Ra of order 5-15 um; Rq = 10 um, "
        "Ra = 8.0 um. Smooth fine scale: a steep roll-off (H = 1, P ~ nu^-3).",
    ),
}

#: Names accepted by :func:`synthetic`, in the order the paper lists the textures.
SYNTHETIC_NAMES: tuple[str, ...] = tuple(MATERIALS)


def synthetic(name: str, seed: int = 0, *, n: int = 20000, dx_um: float = 0.5) -> Texture:
    """A synthetic, material-like height profile: Gaussian noise shaped by a material's PSD.

    Parameters
    ----------
    name : {"wood", "sandpaper", "leather"}
        The material (:data:`MATERIALS`), as in Okamoto & Yamada (2013), Sec. 4.
    seed : int
        Seed of ``numpy.random.default_rng``; no global random state is touched, and the same
        seed gives the same profile bit for bit.
    n, dx_um : int, float
        Samples and interval; the default is the paper's 10 mm at 0.5 um (20,000 samples).

    Returns
    -------
    Texture
        A profile in um with mean exactly removed and RMS roughness exactly ``rq_um``.

    Notes
    -----
    Fourier bin j = 0 .. N/2 of an N-sample profile has spatial frequency nu_j = j / (N dx).
    Its coefficient is Z_j sqrt(P(nu_j)), with Z_j = a_j + i b_j, a_j and b_j independent
    standard normal (a random phase and a Rayleigh amplitude), Z_0 = 0 (zero mean) and a
    zero Nyquist bin; P is the material's PSD (:meth:`MaterialModel.psd`). The profile is
    the inverse real FFT, its mean removed and scaled to Rq exactly. This is a stationary
    Gaussian random surface with the model's spectrum: irregular, not a grating. Being built
    from whole Fourier periods, it is periodic over its length, so it loops without a seam
    when played repeatedly, as the paper plays its profiles. At the paper's hand speed of
    50 mm/s nu (1/mm) is felt at 50 nu Hz, so the peaks sit at about 100 Hz (wood), 333 Hz
    (sandpaper) and 67 Hz (leather), and most energy lies within 5-500 Hz.

    ========= ======= ======= ============= =========
    material  Rq (um) Ra (um) spacing (mm)  peak (Hz)
    ========= ======= ======= ============= =========
    wood      5.0     4.0     0.5 and 0.08  100
    sandpaper 20.0    16.0    0.15          333
    leather   10.0    8.0     0.75          67
    ========= ======= ======= ============= =========

    These are plausible modelled values, not measurements; see ``MaterialModel.basis``.

    The same seed gives the same bits on every numpy from the floor (1.26) up: the PSD's
    ``exp``, ``log`` and ``pow``, the sums and the inverse DFT are those of
    :mod:`experiment.codec.textures.exact`, elementwise IEEE arithmetic in a fixed order
    (numpy's own ``exp``, ``power`` and FFT changed between versions).
    """
    model = _check_arguments(name, seed, n, dx_um)
    n, dx = int(n), float(dx_um)
    x = _gaussian_profile(model, np.random.default_rng(int(seed)), n, dx)
    rms = math.sqrt(exact.exact_sum(x * x) / n)
    if not rms > 0:
        raise InputError(
            f"texture {name!r}: no energy on this grid (n={n}, dx_um={dx_um}); "
            "use a longer or finer profile"
        )
    x *= model.rq_um / rms
    source = f"synthetic:{name}:seed={int(seed)}"
    if n != 20000 or dx != 0.5:
        source += f":n={n}:dx_um={dx!r}"
    return Texture(
        values=x,
        kind="profile",
        dx_um=dx,
        name=name,
        source=source,
        unit="um",
        meta={"model": name, "seed": int(seed), "rq_um": model.rq_um},
    )


def _check_arguments(name: str, seed: int, n: int, dx_um: float) -> MaterialModel:
    """The material of ``name``, after checking the arguments of :func:`synthetic`."""
    model = MATERIALS.get(name) if isinstance(name, str) else None
    if model is None:
        raise InputError(f"unknown texture {name!r}; valid names: {', '.join(SYNTHETIC_NAMES)}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 16 <= n <= MAX_SAMPLES:
        raise InputError(f"n must be an integer in 16..{MAX_SAMPLES}, got {n!r}")
    if not is_real(dx_um) or not math.isfinite(dx_um) or dx_um <= 0:
        raise InputError(f"dx_um must be a positive number, got {dx_um!r}")
    return model


def _gaussian_profile(
    model: MaterialModel, rng: np.random.Generator, n: int, dx_um: float
) -> NDArray[np.float64]:
    """N samples of a zero-mean Gaussian random profile with the spectrum of ``model``.

    Fourier bin j has the coefficient Z_j sqrt(P(nu_j)), nu_j = j / (N dx), with
    Z_j = a_j + i b_j standard normal; the mean and the Nyquist bin are zero (see
    :func:`synthetic`). The result is not yet scaled to Rq.
    """
    m = n // 2 + 1
    nu = np.arange(m) / (n * dx_um * 1e-3)  # Fourier bin j: j / (N dx), cycles/mm
    amp = np.sqrt(model.psd(nu))
    amp[0] = 0.0
    if n % 2 == 0:
        amp[-1] = 0.0  # the Nyquist bin cannot carry a random phase
    g = rng.standard_normal((2, m))
    x = exact.irfft(g[0] * amp, g[1] * amp, n)
    x -= exact.exact_sum(x) / n
    return x
