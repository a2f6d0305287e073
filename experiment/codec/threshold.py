"""Vibrotactile detection-threshold curves and threshold truncation.

Okamoto & Yamada (2013, Sec. 3.4) delete every spectral component whose amplitude lies below
a detection-threshold curve T(f) shifted by b0 dB. Curves are data: a small CSV
(``frequency_hz,threshold_db_re_1um``) whose header names its source, validated against
``data_schema/threshold_curve.schema.json``. Between rows the curve is linear in dB against
log10(f); beyond the end rows it is held constant.

A measured curve (``vibrotex thresholds``) has three more columns, ``ci_low_db,ci_high_db,n``
(the interval of each threshold and the participants behind it), and provenance comments
``# dataset:``, ``# participants:``, ``# procedure:``, ``# date:``, ``# contactor:``; the codec
reads the first two columns only.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment import schemas
from experiment.errors import InputError
from experiment.fileio import quote_start, read_bounded

__all__ = [
    "CURVE_DIR",
    "CURVE_NAMES",
    "DEFAULT_CURVE",
    "ThresholdCurve",
    "load_curve",
    "parse_curve",
    "amplitude_db",
    "curve_path",
    "curve_sha256",
]

CURVE_DIR = Path(__file__).resolve().parent / "data"
#: Curves shipped with vibrotex, by name.
CURVE_NAMES = ("fingertip-default", "vcpwq-shape")
DEFAULT_CURVE = "fingertip-default"
_MAX_CURVE_BYTES = 1 << 20
#: The header of a curve file, and the optional columns of a measured one.
_HEADER = ["frequency_hz", "threshold_db_re_1um"]
_EXTRA = ["ci_low_db", "ci_high_db", "n"]
#: Comment keys that make up a measured curve's provenance.
PROVENANCE_KEYS = ("dataset", "participants", "procedure", "date", "contactor")


@dataclass(frozen=True, eq=False)
class ThresholdCurve:
    """A detection-threshold curve T(f) in dB re 1 um peak displacement.

    Parameters
    ----------
    frequency_hz : ndarray
        Strictly increasing knot frequencies (Hz).
    threshold_db : ndarray
        Threshold at each knot, dB re 1 um peak.
    source : str
        What the curve rests on (the file's ``# source:`` line).
    name : str
        Name or path it was loaded from.
    """

    frequency_hz: NDArray[np.float64]
    threshold_db: NDArray[np.float64]
    source: str
    name: str

    @property
    def _logf(self) -> NDArray[np.float64]:
        return np.log10(self.frequency_hz)

    def at(self, f_hz: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Threshold T(f) in dB re 1 um, linear in log10 f, constant beyond the ends.

        Frequencies <= 0 (the mean, k = 0) get the value at the lowest knot.
        """
        f = np.asarray(f_hz, dtype=np.float64)
        lf = np.log10(np.maximum(f, self.frequency_hz[0]))
        return np.interp(lf, self._logf, self.threshold_db)

    def min_over_band(
        self, f_lo: NDArray[np.floating], f_hi: NDArray[np.floating]
    ) -> NDArray[np.float64]:
        """Lowest threshold over each frequency interval [f_lo, f_hi].

        A component of spatial frequency nu is felt at f = v nu for every hand velocity v in
        [v_min, v_max], i.e. over [v_min nu, v_max nu]. The curve is piecewise linear in
        log f, so its minimum over an interval lies at an end of the interval or at a knot
        inside it.
        """
        lo = np.asarray(f_lo, dtype=np.float64)
        hi = np.asarray(f_hi, dtype=np.float64)
        out = np.minimum(self.at(lo), self.at(hi))
        for fk, tk in zip(self.frequency_hz, self.threshold_db, strict=True):
            inside = (lo <= fk) & (fk <= hi)
            np.minimum(out, np.where(inside, tk, np.inf), out=out)
        return out

    def as_dict(self) -> dict:
        """JSON-able form, as validated by ``threshold_curve.schema.json``."""
        return {
            "source": self.source,
            "points": [
                {"frequency_hz": float(f), "threshold_db_re_1um": float(t)}
                for f, t in zip(self.frequency_hz, self.threshold_db, strict=True)
            ],
        }


def amplitude_db(amplitude_um: NDArray[np.floating]) -> NDArray[np.float64]:
    """20 log10(a / 1 um); zero amplitude gives -inf (always below threshold)."""
    a = np.asarray(amplitude_um, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(a)


def parse_curve(text: str, *, name: str = "<curve>") -> ThresholdCurve:
    """Parse and validate the CSV text of a threshold curve.

    Raises
    ------
    InputError
        With the file name and the line of the first problem.
    """
    source = None
    comments: list[str] = []
    rows: list[tuple[int, list[str]]] = []
    header_seen = False
    width = len(_HEADER)
    for lineno, raw in enumerate(io.StringIO(text), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            body = line[1:].strip()
            if source is None and body.lower().startswith("source:"):
                source = body[len("source:") :].strip()
            else:
                comments.append(body)
            continue
        cells = next(csv.reader([line]))
        if not header_seen:
            head = [c.strip() for c in cells]
            if head not in (_HEADER, _HEADER + _EXTRA):
                raise InputError(
                    f"line {lineno}: expected header 'frequency_hz,threshold_db_re_1um', "
                    f"got {quote_start(line)}",
                    path=name,
                )
            header_seen = True
            width = len(head)
            continue
        rows.append((lineno, cells))
    if source is None:
        raise InputError(
            "missing '# source: ...' comment naming what the curve rests on", path=name
        )
    if not header_seen:
        raise InputError("no 'frequency_hz,threshold_db_re_1um' header row", path=name)
    points = [_point(lineno, cells, width, name) for lineno, cells in rows]
    doc: dict = {"source": source, "comments": comments, "points": points}
    prov = _provenance(comments)
    if prov:
        doc["provenance"] = prov
    problems = schemas.errors(doc, "threshold_curve")
    if problems:
        raise InputError(f"invalid threshold curve: {problems[0]}", path=name)
    freq = np.array([p["frequency_hz"] for p in points])
    if np.any(np.diff(freq) <= 0):
        bad = int(np.flatnonzero(np.diff(freq) <= 0)[0]) + 1
        raise InputError(
            f"line {rows[bad][0]}: frequencies must increase strictly ({freq[bad]:g} Hz after "
            f"{freq[bad - 1]:g} Hz)",
            path=name,
        )
    thr = np.array([p["threshold_db_re_1um"] for p in points])
    return ThresholdCurve(frequency_hz=freq, threshold_db=thr, source=source, name=name)


def _point(lineno: int, cells: list[str], width: int, name: str) -> dict:
    """One row: frequency and threshold, and a measured curve's interval and count."""
    if len(cells) != width:
        raise InputError(f"line {lineno}: expected {width} values, got {len(cells)}", path=name)
    try:
        vals = [float(c) for c in cells]
    except ValueError:
        raise InputError(
            f"line {lineno}: not a number: {quote_start(','.join(cells))}", path=name
        ) from None
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"line {lineno}: values must be finite", path=name)
    point = {"frequency_hz": vals[0], "threshold_db_re_1um": vals[1]}
    if width > 2:
        if not vals[4].is_integer():
            raise InputError(f"line {lineno}: n must be a whole number", path=name)
        point.update(ci_low_db=vals[2], ci_high_db=vals[3], n=int(vals[4]))
    return point


def _provenance(comments: list[str]) -> dict[str, str]:
    """``key: value`` comments whose key is one of :data:`PROVENANCE_KEYS`."""
    out = {}
    for c in comments:
        key, sep, value = c.partition(":")
        if sep and key.strip() in PROVENANCE_KEYS and key.strip() not in out:
            out[key.strip()] = value.strip()
    return out


def load_curve(name_or_path: str | Path) -> ThresholdCurve:
    """Load a shipped curve by name (see :data:`CURVE_NAMES`) or a CSV file by path."""
    key = str(name_or_path)
    if key in CURVE_NAMES:
        return _load_shipped(key)
    path = Path(key)
    if not path.exists():
        raise InputError(
            f"threshold curve not found (shipped curves: {', '.join(CURVE_NAMES)})", path=key
        )
    try:
        raw = read_bounded(path, _MAX_CURVE_BYTES)  # regular files only: a FIFO cannot hang
    except InputError as exc:
        raise InputError(f"threshold curve: {exc.message}", path=key) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"threshold curve is not UTF-8 (byte {exc.start})", path=key) from None
    return parse_curve(text, name=key)


_SHIPPED: dict[str, ThresholdCurve] = {}


def _load_shipped(name: str) -> ThresholdCurve:
    if name not in _SHIPPED:
        path = CURVE_DIR / f"{name}.csv"
        _SHIPPED[name] = parse_curve(path.read_text(encoding="utf-8"), name=name)
    return _SHIPPED[name]


def curve_path(name_or_path: str | Path) -> Path:
    """The CSV file of a shipped curve (by name) or the path itself."""
    key = str(name_or_path)
    return CURVE_DIR / f"{key}.csv" if key in CURVE_NAMES else Path(key)


def curve_sha256(name_or_path: str | Path) -> str:
    """SHA-256 of a curve's CSV bytes (a shipped curve's file for a name): its provenance."""
    path = curve_path(name_or_path)
    try:
        if path.stat().st_size > _MAX_CURVE_BYTES:
            raise InputError("threshold curve file is larger than 1 MiB", path=path)
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise InputError(f"cannot read threshold curve: {exc.strerror or exc}", path=path) from None
