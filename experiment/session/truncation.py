"""How many components survive threshold truncation, for each b0 of a rating protocol.

Threshold truncation (Okamoto & Yamada 2013, Sec. 3.4) keeps the DCT components whose peak
amplitude reaches the detection-threshold curve shifted by b0 dB, 20 log10(A_k / 1 um) >=
T(f_k) + b0 (:func:`experiment.codec.scene.supra_threshold`, in the scene of the condition:
velocity or velocity range, band limit). Whether a protocol's b0 grid spans the interesting
range depends on the curve: with a curve that is too high, every b0 deletes nearly everything;
too low, nothing. :func:`truncation_table` counts, for every texture, curve and b0 of a
protocol's threshold conditions, the vibration components (k >= 1; the mean is always kept)
above the shifted curve out of the in-band ones, without encoding anything
(``vibrotex protocol preview`` prints it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["truncation_table"]


def truncation_table(proto: Any) -> list[dict[str, Any]]:
    """One row per (texture, curve, b0) of the threshold conditions of ``proto``, in order.

    Each row: ``texture``, ``curve``, ``shift_db``, ``in_band`` (vibration components the
    display and skin limits keep, K - 1), ``kept`` (of those, the supra-threshold ones) and
    ``methods`` (the threshold methods with this b0) and ``note``
    (:func:`experiment.codec.scene.curve_coverage_note`: the band reaching above the curve's
    last knot, or None).
    """
    from experiment.codec import dct
    from experiment.codec.pipeline import CodecParams, band_limit
    from experiment.codec.scene import curve_coverage_note, supra_threshold, threshold_db
    from experiment.codec.threshold import load_curve

    rows: dict[tuple[str, str, float], dict[str, Any]] = {}
    notes: dict[tuple[str, str], str | None] = {}  # per texture and curve: the band is theirs
    spectra: dict[tuple[str, int], Any] = {}
    for c in proto.conditions:
        if not c.method.startswith("threshold"):
            continue
        params = CodecParams(**c.codec)
        shift = params.shift_db
        assert shift is not None  # CodecParams: a threshold method has its b0
        key = (c.texture, params.curve, float(shift))
        if key in rows:
            rows[key]["methods"].append(c.method)
            continue
        tex = proto.load_texture(c.texture)
        if (c.texture, params.curve) not in notes:
            notes[(c.texture, params.curve)] = curve_coverage_note(tex, params)
        k = band_limit(tex, params)
        if (c.texture, k) not in spectra:
            spectra[(c.texture, k)] = dct.dct(tex.values)[:k]
        coef = spectra[(c.texture, k)]
        thr = threshold_db(tex, k, params, load_curve(params.curve))
        mask = supra_threshold(coef, tex.n, thr, float(shift))
        rows[key] = {
            "texture": c.texture,
            "curve": params.curve,
            "shift_db": float(shift),
            "in_band": int(k - 1),
            "kept": int(np.count_nonzero(mask[1:])),
            "methods": [c.method],
            "note": notes[(c.texture, params.curve)],
        }
    return list(rows.values())
