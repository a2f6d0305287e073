"""A simulated participant for detection trials: a psychometric function around a curve.

Participant i detects a sinusoid of frequency f and level x (dB re 1 um peak) with probability

    P(correct or yes) = psi(x; t_i(f), beta, g, l)      (experiment.psychophysics.psychometric)

around the participant's own threshold curve t_i(f) = T(f) + o_i + e_i(f): the curve T given
to the model (``vibrotex run --observer-curve FILE``), an overall offset o_i ~ N(0,
``offset_sd_db``) and a frequency-specific deviation e_i(f) ~ N(0, ``frequency_sd_db``), all
drawn from the study seed and the participant id (between-participant spreads of a few dB, as
vibrotactile thresholds show; the values are a modelling choice). In 2IFC the guess rate is 0.5;
in yes/no it is the participant's false-alarm rate, answered on catch trials too.

Determinism: the participant's offsets come from ``default_rng([seed, crc32(id), 12])`` (and
the frequency in mHz for e_i(f)), each answer from ``default_rng([seed, crc32(id), trial,
attempt, 12])``; a re-presented trial gets a fresh draw, a replayed session the same answers.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from experiment.errors import InputError
from experiment.psychophysics.psychometric import FAMILIES, psi

__all__ = ["DetectionParams", "DetectionObserver"]

#: A salt that keeps these draws apart from the rating model's (experiment.session.observer).
_SALT = 12


@dataclass(frozen=True)
class DetectionParams:
    """Parameters of the simulated detector.

    Attributes
    ----------
    family : {"weibull", "logistic"}
        Shape of the psychometric function.
    slope : float
        beta; 3 is typical of vibrotactile detection in 2IFC (a modelling choice).
    lapse : float
        Lapse rate (careless answers): 0.02.
    false_alarm : float
        P(yes) without a stimulus in yes/no: 0.05.
    offset_sd_db, frequency_sd_db : float
        Between-participant spread of the whole curve and of each frequency (dB).
    """

    family: str = "weibull"
    slope: float = 3.0
    lapse: float = 0.02
    false_alarm: float = 0.05
    offset_sd_db: float = 3.0
    frequency_sd_db: float = 1.5

    def __post_init__(self) -> None:
        ok = (
            self.family in FAMILIES
            and self.slope > 0
            and 0 <= self.lapse < 0.5
            and 0 <= self.false_alarm < 0.5
            and self.offset_sd_db >= 0
            and self.frequency_sd_db >= 0
        )
        if not ok:
            raise InputError(f"detection observer: invalid parameters {self}")

    def as_dict(self) -> dict:
        """JSON-able fields."""
        return asdict(self)


def _id_hash(participant: str) -> int:
    return zlib.crc32(participant.encode("utf-8"))


@dataclass
class DetectionObserver:
    """One simulated participant answering detection trials.

    Parameters
    ----------
    participant : str
    seed : int
    threshold_db : callable
        The curve T: frequency (Hz) -> threshold (dB re 1 um), e.g.
        ``experiment.codec.threshold.load_curve(path).at``.
    params : DetectionParams

    Examples
    --------
    >>> obs = DetectionObserver("P01", 1, lambda f: -20.0 + 0.0 * f)
    >>> obs.answer_2ifc(250.0, 20.0, target=2, trial=1)[0]  # 40 dB above threshold
    2
    """

    participant: str
    seed: int
    threshold_db: Callable[[float], float]
    params: DetectionParams = field(default_factory=DetectionParams)
    offset_db: float = field(init=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(
            [int(self.seed) & 0xFFFFFFFF, _id_hash(self.participant), _SALT]
        )
        self.offset_db = float(rng.normal(0.0, self.params.offset_sd_db))

    def own_threshold_db(self, frequency_hz: float) -> float:
        """t_i(f) = T(f) + o_i + e_i(f): this participant's true threshold at ``frequency_hz``."""
        mhz = int(round(float(frequency_hz) * 1000.0))
        rng = np.random.default_rng(
            [int(self.seed) & 0xFFFFFFFF, _id_hash(self.participant), _SALT, mhz]
        )
        dev = float(rng.normal(0.0, self.params.frequency_sd_db))
        base = float(np.asarray(self.threshold_db(float(frequency_hz))))
        if not math.isfinite(base):
            raise InputError(f"observer curve has no finite threshold at {frequency_hz} Hz")
        return base + self.offset_db + dev

    def p_positive(self, frequency_hz: float, level_db: float, paradigm: str) -> float:
        """P(correct) in ``"2ifc"``, P(yes) in ``"yesno"`` (``level_db = -inf``: no stimulus)."""
        p = self.params
        guess = 0.5 if paradigm == "2ifc" else p.false_alarm
        if paradigm not in ("2ifc", "yesno"):
            raise InputError(f"paradigm must be 2ifc or yesno, got {paradigm!r}")
        t = self.own_threshold_db(frequency_hz)
        return float(psi(level_db, t, p.slope, guess, p.lapse, p.family))

    def _rng(self, trial: int, attempt: int) -> np.random.Generator:
        return np.random.default_rng(
            [
                int(self.seed) & 0xFFFFFFFF,
                _id_hash(self.participant),
                int(trial),
                int(attempt),
                _SALT,
            ]
        )

    @staticmethod
    def _rt(rng: np.random.Generator, p: float) -> float:
        """A response time: log-normal around 0.8 s, slower when the answer is uncertain."""
        doubt = 1.0 - abs(2.0 * p - 1.0)
        return float(np.exp(rng.normal(math.log(0.8), 0.25)) * (1.0 + 0.6 * doubt))

    def answer_2ifc(
        self, frequency_hz: float, level_db: float, *, target: int, trial: int, attempt: int = 1
    ) -> tuple[int, float]:
        """The interval (1 or 2) the participant names, and a response time (s)."""
        if target not in (1, 2):
            raise InputError("2IFC target interval must be 1 or 2")
        p = self.p_positive(frequency_hz, level_db, "2ifc")
        rng = self._rng(trial, attempt)
        correct = bool(rng.random() < p)
        return (target if correct else 3 - target), self._rt(rng, p)

    def answer_yesno(
        self, frequency_hz: float, level_db: float, *, trial: int, attempt: int = 1
    ) -> tuple[bool, float]:
        """Whether the participant says "yes" (``level_db = -inf``: a catch trial), and a time."""
        p = self.p_positive(frequency_hz, level_db, "yesno")
        rng = self._rng(trial, attempt)
        return bool(rng.random() < p), self._rt(rng, p)
