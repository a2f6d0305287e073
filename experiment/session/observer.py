"""A simulated participant: seeded, deterministic, calibrated, and consistent with the analysis.

The model rates the dissimilarity of a pair of textures on the four-point scale of
Okamoto & Yamada (2013): same (0), probably same (1), probably different (2), different (3).

Model
-----
1. **Spectra.** Both textures are turned into orthonormal DCT-II spectra
   (:mod:`experiment.codec.dct`); component k has peak amplitude A_k = |C_k| sqrt(2/N) um and, at
   hand velocity v, temporal frequency f_k = v k / (2 N dx) (Okamoto & Yamada 2013, Sec. 3.1).
   Only the skin's band ``band_hz`` (10..1000 Hz by default) is considered.
2-3. **Detection and intensity.** The threshold is the shipped curve T(f) plus
   ``threshold_offset_db``: the curve's absolute anchor is an assumption (REFERENCES.md), so
   the offset is a free parameter, calibrated below. Then one of three models
   (``ObserverParams.model``):

   ``"bands"`` (default). Half-octave bands anchored at 250 Hz (``band_width_octaves``),
   each summing energy in units of the detection threshold (spectral summation):
   E_b = sqrt(1 + sum (A_k / T(f_k))^2). The 1 is the band's detection floor: a band whose
   content is far below threshold contributes nothing, while many small sub-threshold
   components together can matter. Bands narrower than the two tactile channels see where
   in frequency a codec moves energy: a quantizer's error that keeps a channel's total
   energy but moves it between frequencies is felt.
   ``"channels"``. The same summation in two channels only: non-Pacinian below 40 Hz and
   Pacinian from 40 Hz to 1 kHz (REFERENCES.md: non-Pacinian about 8-31.5 Hz, Pacinian
   about 63-250 Hz; 40 Hz is where Verrillo's curve leaves its flat part). It is blind to
   errors that keep a channel's energy, which makes its D of the paper's quantizer erratic
   in L (sandpaper, seed 2: D is smaller at L = 6 than at L = 8 with the shipped anchor,
   smaller at L = 8 than at L = 10 with the curve unshifted).
   ``"octaves"``. A component counts only when it is above T(f_k) in either texture; counted
   components are grouped in octave bands, E_b = sqrt(sum A_k^2 + T_b^2) with T_b the band's
   lowest threshold amplitude. It cannot sum sub-threshold components.
4. **Weber's law.** The difference in band b, in just-noticeable differences, is
   d_b = |ln(E_b' / E_b)| / ln(1 + w), with the Weber fraction w = 0.15 (the middle of the
   0.1-0.2 that the seed paper takes for vibration amplitude; REFERENCES.md).
5. **Pooling.** D = (sum_b d_b^p)^(1/p), Minkowski pooling with p = 2 (a modelling choice).
6. **Transducer.** The felt difference is S = (D / D_0)^gamma (``d0_jnd``,
   ``transducer_exponent``): S = 1 at D = D_0, and a difference well below D_0 is hardly
   felt (the steepness of a psychometric function; a modelling choice).
7. **Individual differences and response.** Participant i has a sensitivity gain
   g_i ~ LogNormal(0, ``gain_sd``) and a criterion bias b_i ~ Normal(0, ``bias_sd``). On each
   trial the internal value is psi = g_i S + b_i + e, e ~ Normal(0, ``noise_sd``), and the
   rating is the number of criteria c = (0.5, 1.0, 2.0) below psi.

Decision: what the analysis will find
-------------------------------------
:meth:`Observer.detectable` and :meth:`Observer.implied_acceptable` do not use a threshold on
D of their own. They predict the analysis's decision (:mod:`experiment.session.detection`):
the expected paired rating difference mu_d against the control pairs and its SD sigma_d over
participants (closed forms, integrated over g and b), the noncentral t of a paired t-test of
n participants with noncentrality sqrt(n) mu_d / sigma_d, the one-sided p of its median
outcome, the study's correction over the levels (Holm) and the paper rule, with the
analysis's own functions. Model and analysis cannot disagree by construction of the rule;
they can only disagree by chance, and :func:`experiment.session.detection.simulate_family`
says how often.

Calibration
-----------
``threshold_offset_db`` = 12.25 dB and ``d0_jnd`` = 4.75 are fitted
(:mod:`experiment.session.calibration`), at the chosen ``transducer_exponent`` = 5 (the
pattern rewards any steeper transducer, so gamma is a modelling choice), to the paper's
published pattern on the
synthetic textures of the shipped protocols, for 8 participants and their design (4
repetitions, 8 control pairs, one-sided alpha = 0.05, Holm): wood, linear L = 14 not
significant and L <= 12 significant; wood truncation significant from b0 = 4 dB; sandpaper
significant at 18.8 % (L = 8) and below. The fit maximises the smallest probability, over
those levels, that the analysis decides a level as the paper did; it is 0.81 (wood L = 14
is significant in about 19 % of studies): the D of the mildest significant level and of the
most different non-significant one differ by a factor 1.3 only, so the pattern sits near a
knife edge that no steepness removes. ``python -m experiment.session.calibration`` prints
the fit and the sensitivity of the implied levels to every parameter.

The noise-free expected rating of the population-average participant (g = 1, b = 0) is
E[r | D] = sum_j Phi((S - c_j) / noise_sd) (:func:`expected_rating`).

Determinism: participant parameters come from ``numpy.random.default_rng([seed, id hash])``
and each trial's noise from ``default_rng([seed, id hash, trial])``; the model never touches
global random state, and re-presenting a trial (after a crash or a skip) gives the same answer.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from experiment.codec import dct as _dct
from experiment.codec.textures import Texture
from experiment.errors import InputError
from experiment.session import detection
from experiment.session.detection import DEFAULT_DESIGN, Design, RatingModel, difference_moments

__all__ = [
    "Design",
    "ObserverParams",
    "Observer",
    "felt",
    "rating_model",
    "perceived_difference",
    "expected_rating",
    "band_differences",
]

#: Criteria on the internal scale (JND units) between ratings 0|1, 1|2 and 2|3.
DEFAULT_CRITERIA = (0.5, 1.0, 2.0)


@dataclass(frozen=True)
class ObserverParams:
    """Parameters of the simulated participant, with their basis.

    Attributes
    ----------
    weber_fraction : float
        Amplitude difference threshold dA/A; 0.15, the middle of 0.1-0.2 (REFERENCES.md,
        as the seed paper takes it).
    velocity_mm_s : float
        Hand velocity for the spectra; 50 mm/s as in Okamoto & Yamada (2013).
    band_hz : (float, float)
        Frequencies considered; 10 Hz to 1 kHz, the skin's vibrotactile range.
    model : {"bands", "channels", "octaves"}
        Band structure and detection rule (module docstring, steps 2-3).
    channel_edges_hz : tuple of float
        Channel boundaries for ``model="channels"``: (10, 40, 1000) Hz.
    bands_per_octave : int
        Band width for ``model="octaves"`` (1: octave bands; modelling choice).
    pooling_p : float
        Minkowski exponent for pooling across bands (2; a modelling choice).
    transducer_exponent : float
        gamma in S = (D / D_0)^gamma (psychometric steepness, a modelling choice).
    d0_jnd : float
        D_0, the pooled difference (in JNDs) felt as S = 1, the criterion between
        "probably same" and "probably different".
    criteria : (float, float, float)
        Rating criteria in JND units; 1.0 separates "probably same" from "probably different".
    noise_sd : float
        Trial-to-trial noise on the internal scale (JND units; modelling choice, gives a
        control-pair mean rating near 0.2).
    bias_sd, gain_sd : float
        Between-participant spread of criterion bias (JND units) and log-sensitivity.
    curve : str
        Threshold curve name or CSV path (:func:`experiment.codec.threshold.load_curve`).
    threshold_offset_db : float
        Added to the curve (dB): the absolute level of the shipped curve is an assumption
        (REFERENCES.md), so its anchor is a free parameter of the observer.
    band_width_octaves : float
        Width of the summation bands of ``model="bands"`` (octaves, anchored at 250 Hz).
    """

    weber_fraction: float = 0.15
    velocity_mm_s: float = 50.0
    band_hz: tuple[float, float] = (10.0, 1000.0)
    model: str = "bands"
    channel_edges_hz: tuple[float, ...] = (10.0, 40.0, 1000.0)
    bands_per_octave: int = 1
    pooling_p: float = 2.0
    transducer_exponent: float = 5.0
    criteria: tuple[float, float, float] = DEFAULT_CRITERIA
    noise_sd: float = 0.35
    bias_sd: float = 0.15
    gain_sd: float = 0.2
    curve: str = "fingertip-default"
    threshold_offset_db: float = 12.25
    band_width_octaves: float = 0.5
    d0_jnd: float = 4.75

    def __post_init__(self) -> None:
        if not 0 < self.weber_fraction < 1:
            raise InputError(
                f"observer: weber_fraction must be in (0, 1), got {self.weber_fraction}"
            )
        if not self.velocity_mm_s > 0:
            raise InputError("observer: velocity_mm_s must be positive")
        lo, hi = self.band_hz
        if not 0 < lo < hi:
            raise InputError(f"observer: band_hz must be 0 < lo < hi, got {self.band_hz}")
        if self.model not in ("bands", "channels", "octaves"):
            raise InputError(
                f"observer: model must be 'bands', 'channels' or 'octaves', got {self.model!r}"
            )
        if not (0.05 <= self.band_width_octaves <= 4 and math.isfinite(self.threshold_offset_db)):
            raise InputError(
                "observer: band_width_octaves must be in 0.05..4 and threshold_offset_db finite"
            )
        e = self.channel_edges_hz
        if len(e) < 2 or any(b <= a for a, b in zip(e[:-1], e[1:], strict=True)) or e[0] <= 0:
            raise InputError(f"observer: channel_edges_hz must increase from > 0, got {e}")
        if not self.transducer_exponent > 0 or not self.d0_jnd > 0:
            raise InputError("observer: transducer_exponent and d0_jnd must be positive")
        if self.bands_per_octave < 1 or self.pooling_p < 1:
            raise InputError("observer: bands_per_octave and pooling_p must be >= 1")
        c = self.criteria
        if len(c) != 3 or not (c[0] < c[1] < c[2]):
            raise InputError(f"observer: criteria must be 3 increasing numbers, got {c}")
        if self.noise_sd <= 0 or self.bias_sd < 0 or self.gain_sd < 0:
            raise InputError("observer: noise_sd must be > 0, bias_sd and gain_sd >= 0")


ThresholdFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def _threshold_fn(curve: str) -> ThresholdFn:
    from experiment.codec.threshold import load_curve

    return load_curve(curve).at


def band_differences(
    reference: Texture,
    other: Texture,
    *,
    params: ObserverParams = ObserverParams(),
    threshold_db: ThresholdFn | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-band Weber differences d_b (JND units) between two profiles.

    Returns ``(band_centres_hz, d_b)``. See the module docstring, steps 1-4.

    Parameters
    ----------
    reference, other : Texture
        Height profiles (``kind="profile"``) with the same sampling interval. When their
        lengths differ, the spectra are compared at equal frequencies by truncating the
        longer one's frequency grid to the shorter's.
    threshold_db : callable, optional
        f (Hz) -> threshold in dB re 1 um peak; defaults to ``params.curve``.
    """
    for t in (reference, other):
        if t.kind != "profile":
            raise InputError(f"observer: texture {t.name!r} is not a height profile")
    if not math.isclose(reference.dx, other.dx, rel_tol=1e-9):
        raise InputError(
            f"observer: sampling intervals differ ({reference.dx_um} vs {other.dx_um} um)"
        )
    f, a_ref, a_oth = felt_spectra(reference, other, params)
    return differences_from_spectra(f, a_ref, a_oth, params=params, threshold_db=threshold_db)


def felt_spectra(
    reference: Texture, other: Texture, params: ObserverParams = ObserverParams()
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(f_k, A_k of the reference, A_k of the other) over the skin's band (step 1).

    Peak amplitudes A_k = |C_k| sqrt(2/N) um at f_k = v k / (2 N dx); the other texture's
    spectrum is interpolated onto the reference's frequencies when the lengths differ.
    """
    lo, hi = params.band_hz
    amps, freqs = [], []
    for t in (reference, other):
        c = _dct.dct(t.values)
        k = np.arange(c.size)
        amps.append(_dct.peak_amplitude(c, t.n))
        freqs.append(_dct.temporal_frequency_hz(k, t.n, t.dx, params.velocity_mm_s))
    # Compare on the reference's frequency grid (identical N is the normal case).
    if reference.n != other.n:
        amps[1] = np.interp(freqs[0], freqs[1], amps[1], right=0.0)
    f = freqs[0]
    inband = (f >= lo) & (f <= hi)
    return f[inband], amps[0][inband], amps[1][inband]


def differences_from_spectra(
    f: NDArray[np.float64],
    a_ref: NDArray[np.float64],
    a_oth: NDArray[np.float64],
    *,
    params: ObserverParams = ObserverParams(),
    threshold_db: ThresholdFn | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-band Weber differences d_b from the in-band spectra of :func:`felt_spectra`
    (steps 2-4). Returns ``(band_centres_hz, d_b)``."""
    thr = threshold_db or _threshold_fn(params.curve)
    lo, hi = params.band_hz
    t_db = np.asarray(thr(f), dtype=np.float64) + params.threshold_offset_db
    t_amp = 10.0 ** (t_db / 20.0)
    if params.model == "channels":
        edges = np.asarray(params.channel_edges_hz, dtype=np.float64)
        return _channel_differences(f, a_ref, a_oth, t_amp, edges, params)
    if params.model == "bands":
        return _channel_differences(f, a_ref, a_oth, t_amp, _band_edges(params), params)
    counted = (a_ref > t_amp) | (a_oth > t_amp)
    # Octave (or finer) bands anchored at 250 Hz, the Pacinian optimum.
    step = 1.0 / params.bands_per_octave
    edges_log2 = np.arange(
        math.floor(math.log2(lo / 250.0) / step) * step,
        math.log2(hi / 250.0) + step,
        step,
    )
    idx = np.floor((np.log2(f / 250.0) - edges_log2[0]) / step).astype(int)
    nb = edges_log2.size
    e_ref = np.zeros(nb)
    e_oth = np.zeros(nb)
    np.add.at(e_ref, idx, np.where(counted, a_ref**2, 0.0))
    np.add.at(e_oth, idx, np.where(counted, a_oth**2, 0.0))
    floor = np.full(nb, np.inf)
    np.minimum.at(floor, idx, t_amp**2)
    present = np.isfinite(floor)
    e_ref = np.sqrt(e_ref[present] + floor[present])
    e_oth = np.sqrt(e_oth[present] + floor[present])
    centres = 250.0 * 2.0 ** (edges_log2[present] + step / 2)
    d = np.abs(np.log(e_oth / e_ref)) / math.log1p(params.weber_fraction)
    return centres, d


def _band_edges(params: ObserverParams) -> NDArray[np.float64]:
    """Edges 250 Hz x 2^(j w) of the summation bands of width w octaves covering band_hz."""
    w = params.band_width_octaves
    lo, hi = params.band_hz
    j0 = math.floor(math.log2(lo / 250.0) / w + 1e-9)
    j1 = math.ceil(math.log2(hi / 250.0) / w - 1e-9)
    edges = np.asarray(250.0 * 2.0 ** (np.arange(j0, j1 + 1) * w), dtype=np.float64)
    edges[-1] = max(edges[-1], hi * (1 + 1e-12))  # the top frequency belongs to the last band
    return edges


def _channel_differences(
    f: NDArray[np.float64],
    a_ref: NDArray[np.float64],
    a_oth: NDArray[np.float64],
    t_amp: NDArray[np.float64],
    edges: NDArray[np.float64],
    params: ObserverParams,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weber differences per band (channel) of sensation-weighted energy (docstring, 2-3)."""
    idx = np.searchsorted(edges, f, side="right") - 1
    inside = (idx >= 0) & (idx < edges.size - 1)
    nb = edges.size - 1
    e_ref = np.ones(nb)
    e_oth = np.ones(nb)
    np.add.at(e_ref, idx[inside], (a_ref[inside] / t_amp[inside]) ** 2)
    np.add.at(e_oth, idx[inside], (a_oth[inside] / t_amp[inside]) ** 2)
    centres = np.sqrt(edges[:-1] * edges[1:])
    d = 0.5 * np.abs(np.log(e_oth / e_ref)) / math.log1p(params.weber_fraction)
    return centres, d


def perceived_difference(
    reference: Texture,
    other: Texture,
    *,
    params: ObserverParams = ObserverParams(),
    threshold_db: ThresholdFn | None = None,
) -> float:
    """Pooled supra-threshold difference D (in JNDs) between two textures.

    D = (sum_b d_b^p)^(1/p) over the bands of :func:`band_differences`. Symmetric in its
    arguments; zero for identical textures; D >= 1 is at least one JND. What a participant
    feels of it is S = (D / D_0)^gamma (:func:`felt`): with the defaults (D_0 = 4.75,
    gamma = 5) a difference of a few JNDs is rated like none.
    """
    _, d = band_differences(reference, other, params=params, threshold_db=threshold_db)
    if d.size == 0:
        return 0.0
    return float(np.sum(d**params.pooling_p) ** (1.0 / params.pooling_p))


def felt(d: float, params: ObserverParams = ObserverParams()) -> float:
    """The felt difference S = (D / D_0)^gamma of a pooled difference D (step 6)."""
    return float((d / params.d0_jnd) ** params.transducer_exponent)


def rating_model(params: ObserverParams = ObserverParams()) -> RatingModel:
    """The response stage of ``params`` for :mod:`experiment.session.detection`."""
    return RatingModel(
        criteria=tuple(params.criteria),  # type: ignore[arg-type]
        noise_sd=params.noise_sd,
        bias_sd=params.bias_sd,
        gain_sd=params.gain_sd,
    )


def _phi(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def expected_rating(
    d: float,
    *,
    gain: float = 1.0,
    bias: float = 0.0,
    params: ObserverParams = ObserverParams(),
) -> float:
    """Noise-free expected rating E[r] = sum_j Phi((g S + b - c_j) / sigma), S = felt(D).

    The rating is the number of criteria below psi = g S + b + e with e ~ N(0, sigma^2),
    so E[r] = sum_j P(psi > c_j), a closed form.
    """
    m = gain * felt(d, params) + bias
    return float(sum(_phi((m - c) / params.noise_sd) for c in params.criteria))


def _id_hash(participant: str) -> int:
    return zlib.crc32(participant.encode("utf-8"))


@dataclass
class Observer:
    """One simulated participant.

    Parameters
    ----------
    participant : str
        Participant id; with ``seed`` it fixes the individual gain and bias.
    seed : int
        Study seed.
    params : ObserverParams
        Model parameters (see the module docstring).
    threshold_db : callable, optional
        Override of the threshold curve (f in Hz -> dB re 1 um).

    Examples
    --------
    >>> import numpy as np
    >>> from experiment.codec.textures import Texture
    >>> x = Texture(np.sin(np.arange(2000) / 7.0), dx_um=0.5)
    >>> obs = Observer("P01", seed=1)
    >>> obs.rate(x, x, trial=1)[0] in (0, 1, 2, 3)
    True
    """

    participant: str
    seed: int = 0
    params: ObserverParams = field(default_factory=ObserverParams)
    threshold_db: ThresholdFn | None = None
    gain: float = field(init=False)
    bias: float = field(init=False)
    _cache: dict = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng([int(self.seed) & 0xFFFFFFFF, _id_hash(self.participant)])
        self.gain = float(np.exp(rng.normal(0.0, self.params.gain_sd)))
        self.bias = float(rng.normal(0.0, self.params.bias_sd))

    def difference(self, a: Texture, b: Texture, key: object | None = None) -> float:
        """Perceived difference D of a pair, cached under ``key`` when given."""
        if key is not None and key in self._cache:
            return self._cache[key]
        if self.threshold_db is None:
            self.threshold_db = _threshold_fn(self.params.curve)
        d = perceived_difference(a, b, params=self.params, threshold_db=self.threshold_db)
        if key is not None:
            self._cache[key] = d
        return d

    def rate(
        self, a: Texture, b: Texture, *, trial: int, key: object | None = None
    ) -> tuple[int, float]:
        """Rating 0..3 and a simulated response time (s) for one presentation of a pair.

        Deterministic in (seed, participant, trial). The response time is log-normal around
        1.2 s and slower near a criterion (a modelling choice, for realistic records only).
        """
        d = self.difference(a, b, key)
        rng = np.random.default_rng(
            [int(self.seed) & 0xFFFFFFFF, _id_hash(self.participant), int(trial)]
        )
        s = felt(d, self.params)
        psi = self.gain * s + self.bias + rng.normal(0.0, self.params.noise_sd)
        rating = int(sum(psi > c for c in self.params.criteria))
        near = min(abs(psi - c) for c in self.params.criteria)
        rt = float(np.exp(rng.normal(math.log(1.2), 0.25)) * (1.0 + 0.5 * math.exp(-near / 0.3)))
        return rating, rt

    def expected(self, a: Texture, b: Texture, *, population: bool = True) -> float:
        """Noise-free expected rating of a pair (population-average participant g = 1,
        b = 0, or this participant)."""
        d = self.difference(a, b)
        g, bias = (1.0, 0.0) if population else (self.gain, self.bias)
        return expected_rating(d, gain=g, bias=bias, params=self.params)

    def expected_difference(self, a: Texture, b: Texture, design: Design = DEFAULT_DESIGN) -> float:
        """mu_d: the population's expected paired rating difference against control pairs
        (:func:`experiment.session.detection.difference_moments`)."""
        s = felt(self.difference(a, b), self.params)
        return difference_moments(s, rating_model(self.params), design)[0]

    def predicted_p(self, a: Texture, b: Texture, design: Design = DEFAULT_DESIGN) -> float:
        """The one-sided p the analysis is expected to find for this pair (median outcome)."""
        s = felt(self.difference(a, b), self.params)
        return detection.predicted_p(s, rating_model(self.params), design)

    def detectable(self, a: Texture, b: Texture, design: Design = DEFAULT_DESIGN) -> bool:
        """Whether the analysis's one-sided paired t-test at ``design.alpha`` is expected to
        find the difference: its predicted p is below alpha (power >= 1/2)."""
        return self.predicted_p(a, b, design) < design.alpha

    def implied_acceptable(
        self,
        reference: Texture,
        levels: Sequence[tuple[object, Texture]],
        design: Design = DEFAULT_DESIGN,
    ) -> object | None:
        """The acceptable level the analysis is expected to find, by its own rule.

        ``levels`` runs from the least to the most compressed. The predicted one-sided p of
        every level is adjusted with ``design.correction`` over the levels and the paper rule
        applied (:func:`experiment.session.detection.implied_level`): the most compressed
        level such that it and every less compressed level are not significant. Returns that
        level's label, or None if even the least compressed level is significant.
        """
        felts = [felt(self.difference(reference, t), self.params) for _, t in levels]
        index, _, _ = detection.implied_level(felts, rating_model(self.params), design)
        return None if index is None else levels[index][0]
