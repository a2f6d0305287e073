"""The forward analysis of one texture, computed once for the many encodings of it.

A protocol encodes each texture at many levels and shifts (each shipped paper protocol:
eighteen variants of one wood, sandpaper or leather profile). Steps 1-3 of the pipeline
(:mod:`experiment.codec.pipeline`) do not depend on the level: the removed trend
(:func:`experiment.codec.detrend.fit_trend`), the orthonormal DCT-II of what remains, and,
for the threshold methods, each component's peak amplitude in dB,
20 log10(|C_k| w_k / 1 um) (eq. (2) of the paper, :func:`experiment.codec.dct.peak_amplitude`),
and the zero map of a stored-positions mask that recurs from level to level
(:class:`experiment.codec.streams.ZeroMapMemo`), as do log quantization's stored components.
:class:`TextureSpectra` computes each of them once, with the very calls that
:func:`~experiment.codec.pipeline.encode` makes, and hands out read-only arrays: an
encoding that uses it writes the same bytes as one that does not
(``tests/test_spectra.py`` compares them for every method).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec.detrend import Trend, fit_trend, remove_trend
from experiment.codec.streams import ZeroMapMemo

if TYPE_CHECKING:
    from experiment.codec.textures import Texture

__all__ = ["TextureSpectra"]


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


class TextureSpectra:
    """Trend, spectrum, amplitude spectrum and recurring zero maps of ``texture``, each
    computed on first use.

    Parameters
    ----------
    texture : Texture
        The texture every encoding that is handed this object encodes
        (:func:`~experiment.codec.pipeline.encode` ignores it for any other texture).

    Notes
    -----
    Memory, for the lifetime of the object (one :func:`experiment.session.stimuli.prepare`):
    one N-sample spectrum per detrend kind in use, one K-sample amplitude spectrum per
    (detrend, band) pair and the stored components of each log quantization's (detrend,
    band, range), and zero maps up to :class:`~experiment.codec.streams.ZeroMapMemo`'s bound.
    """

    def __init__(self, texture: Texture) -> None:
        self.texture = texture
        self._trends: dict[str, Trend] = {}
        self._spectra: dict[str, NDArray[np.float64]] = {}
        self._db: dict[tuple[str, int], NDArray[np.float64]] = {}
        #: the zero maps of the stored-positions masks met so far (the same at every level
        #: of log quantization or of a threshold shift)
        self.zeromaps = ZeroMapMemo()
        self._derived: dict[tuple, Any] = {}

    def derived(self, key: tuple, compute: Callable[[], Any]) -> Any:
        """``compute()``, remembered under ``key``: what an encoding derives from the
        spectrum alone (for log quantization the stored components, the same at every L;
        the caller names in the key everything else it depends on). Arrays in it are made
        read-only."""
        if key not in self._derived:
            value = compute()
            for part in value if isinstance(value, tuple) else (value,):
                if isinstance(part, np.ndarray):
                    part.setflags(write=False)
            self._derived[key] = value
        return self._derived[key]

    def trend(self, detrend: str) -> Trend:
        """:func:`~experiment.codec.detrend.fit_trend` of the texture's values."""
        if detrend not in self._trends:
            self._trends[detrend] = fit_trend(self.texture.values, detrend)
        return self._trends[detrend]

    def spectrum(self, detrend: str, k: int) -> NDArray[np.float64]:
        """Components 0..k-1 of the orthonormal DCT-II of the texture less its trend
        (read-only)."""
        from scipy import fft as sfft

        full = self._spectra.get(detrend)
        if full is None:
            trend = self.trend(detrend)
            x = self.texture.values
            if trend.kind == "none":
                full = sfft.dct(x, type=2, norm="ortho")
            else:
                full = sfft.dct(remove_trend(x, trend), type=2, norm="ortho", overwrite_x=True)
            self._spectra[detrend] = full = _frozen(full)
        return full[:k]

    def amplitude_db(self, detrend: str, k: int) -> NDArray[np.float64]:
        """20 log10 of the peak amplitude (um) of components 0..k-1 (read-only): the
        left-hand side of the threshold test (:func:`experiment.codec.scene.supra_threshold`)."""
        from experiment.codec import dct as dctmod
        from experiment.codec.threshold import amplitude_db

        key = (detrend, int(k))
        db = self._db.get(key)
        if db is None:
            c = self.spectrum(detrend, k)
            self._db[key] = db = _frozen(amplitude_db(dctmod.peak_amplitude(c, self.texture.n)))
        return db
