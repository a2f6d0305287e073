"""Reading and writing texture files: :func:`load` (CSV/text, ``.npy``, WAV) and :func:`save`.

Every file we write starts with a provenance line
(:mod:`experiment.codec.textures.provenance`) and is written atomically
(:func:`experiment.fileio.atomic_write`). Files are untrusted input: each loader checks the
size before it reads and refuses NaN/Inf, ragged or non-uniform data with one line that names
the file (:class:`~experiment.errors.InputError`).
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures.checks import (
    check_file,
    choose_unit,
    interval_from_axis,
    make_texture,
    rate_from_axis,
    resolve_kind,
    texture_name,
)
from experiment.codec.textures.model import MAX_SAMPLES, UNIT_RE, Texture, is_real
from experiment.codec.textures.provenance import parse_provenance, prov_float, provenance_line
from experiment.codec.textures.text import load_text
from experiment.errors import InputError
from experiment.fileio import atomic_write, quote_start

__all__ = ["load", "save"]

_PROFILE_FIELDS = ("x_um", "height_um")
_TIME_FIELDS = ("t_s", "value")
_WAV_SUFFIXES = (".wav", ".wave")


def load(
    path: str | os.PathLike[str],
    *,
    dx_um: float | None = None,
    rate_hz: float | None = None,
    name: str | None = None,
    unit: str | None = None,
) -> Texture:
    """Load a height profile or a time signal from CSV/text, ``.npy`` or WAV.

    Parameters
    ----------
    path : path-like
        ``.npy`` and ``.wav`` by extension; any other file is read as CSV/text.
    dx_um : float, optional
        Sampling interval in um of a profile file that does not state it (a bare column of
        heights, a plain ``.npy`` array). Given for a file with an x column, it must agree.
    rate_hz : float, optional
        Marks the input as a time signal sampled at this rate (Hz). Give at most one of
        ``dx_um`` and ``rate_hz``.
    name : str, optional
        Texture name; default: the name in the file's provenance line, else the file stem.
    unit : str, optional
        Unit of a time signal's values where the file does not state it (default ``"arb"``,
        i.e. as recorded). Profiles are always heights in um.

    Returns
    -------
    Texture
        ``kind="time"`` when ``rate_hz`` is given or the file is a time signal (WAV,
        ``t_s`` column); otherwise a profile.

    Raises
    ------
    InputError
        One line naming the file and the problem: missing, empty, too large, not a number
        (with the line), NaN/Inf (with the line), non-uniform x, missing or conflicting
        sampling information.

    Notes
    -----
    Text formats (a ``#`` line may precede the data anywhere; blank lines are skipped):

    - ``x_um,height_um``: a profile; dx from the x column, which must be uniform within
      1 % of the interval (:data:`SPACING_TOLERANCE`).
    - ``height_um`` or no header, one column: heights in um, ``dx_um`` needed (or
      ``rate_hz`` for a bare column holding a time signal, such as the 10 kHz recordings
      of the LMT Haptic Texture Database).
    - ``t_s,value_<unit>``: a time signal; the rate from the t column.

    A provenance line written by :func:`save` supplies ``dx_um``/``rate_hz``, unit and name
    exactly. WAV files are time signals at the file's rate; integer formats are scaled to
    [-1, 1) (unit ``"full_scale"``); of a multi-channel file the first channel is used
    (``meta["channels"]`` says how many there were).
    """
    p = Path(path)
    if dx_um is not None and rate_hz is not None:
        raise InputError(
            "give either dx_um (a profile) or rate_hz (a time signal), not both", path=p
        )
    for label, value in (("dx_um", dx_um), ("rate_hz", rate_hz)):
        if value is not None and (not is_real(value) or not math.isfinite(value) or value <= 0):
            raise InputError(f"{label} must be a positive number, got {value!r}", path=p)
    if unit is not None and not UNIT_RE.match(unit):
        raise InputError(f"unit {unit!r} must be letters, digits or _.^/-", path=p)
    check_file(p)
    suffix = p.suffix.lower()
    if suffix == ".npy":
        return _load_npy(p, dx_um=dx_um, rate_hz=rate_hz, name=name, unit=unit)
    if suffix in _WAV_SUFFIXES:
        if unit is not None:
            raise InputError(
                f"a WAV file holds full-scale samples; unit {unit!r} does not apply "
                "(save the signal as CSV t_s,value_<unit>)",
                path=p,
            )
        return _load_wav(p, dx_um=dx_um, rate_hz=rate_hz, name=name)
    return load_text(p, dx_um=dx_um, rate_hz=rate_hz, name=name, unit=unit)


def _load_npy(
    p: Path,
    *,
    dx_um: float | None,
    rate_hz: float | None,
    name: str | None,
    unit: str | None,
) -> Texture:
    """A ``.npy`` file: a plain 1-D array of values, or the structured array :func:`save` writes."""
    arr = _open_npy(p)
    meta: dict = {"path": str(p), "format": "npy"}
    names = arr.dtype.names
    if names is None:
        return _plain_npy(p, arr, meta, dx_um=dx_um, rate_hz=rate_hz, name=name, unit=unit)
    prov, declared, axis, values = _npy_fields(p, arr, names)
    del arr
    if prov:
        meta["provenance"] = prov
    kind = resolve_kind(p, declared, dx_um=dx_um, rate_hz=rate_hz, what="the array")
    common = {"values": values, "name": texture_name(name, prov, p), "source": str(p)}
    if kind == "profile":
        dx = interval_from_axis(
            p, axis, given=dx_um, stated=prov_float(prov, "dx_um", p), column="x_um", lines=None
        )
        meta["x0_um"] = float(axis[0])
        return make_texture(p, kind="profile", dx_um=dx, unit="um", meta=meta, **common)
    stated = prov_float(prov, "rate_hz", p)
    rate = rate_from_axis(p, axis, given=rate_hz, stated=stated, lines=None)
    meta["t0_s"] = float(axis[0])
    the_unit = choose_unit(p, unit, prov.get("unit") if prov else None)
    if not UNIT_RE.match(the_unit):
        raise InputError(f"provenance line: unit {quote_start(the_unit)} is not valid", path=p)
    return make_texture(p, kind="time", rate_hz=float(rate), unit=the_unit, meta=meta, **common)


def _open_npy(p: Path) -> np.ndarray:
    """Map a ``.npy`` file (no pickles) and check that it is one non-empty 1-D array."""
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a readable .npy file ({msg})", path=p) from None
    if not isinstance(arr, np.ndarray):
        raise InputError("not a single .npy array", path=p)
    if arr.ndim != 1:
        raise InputError(f"expected a 1-D array, got shape {arr.shape}", path=p)
    if arr.size == 0:
        raise InputError("no samples", path=p)
    if arr.size > MAX_SAMPLES:
        raise InputError(f"{arr.size} samples; the limit is {MAX_SAMPLES}", path=p)
    return arr


def _plain_npy(
    p: Path,
    arr: np.ndarray,
    meta: dict,
    *,
    dx_um: float | None,
    rate_hz: float | None,
    name: str | None,
    unit: str | None,
) -> Texture:
    """A plain array of real numbers: the caller's dx_um or rate_hz says what it holds."""
    if arr.dtype.kind not in "fiu":
        raise InputError(f"expected real numbers, got dtype {arr.dtype}", path=p)
    values = np.array(arr, dtype=np.float64)
    kind = resolve_kind(p, None, dx_um=dx_um, rate_hz=rate_hz, what="a plain array")
    common = {"values": values, "name": name or p.stem, "source": str(p), "meta": meta}
    if kind == "profile":
        return make_texture(
            p,
            kind="profile",
            dx_um=float(dx_um),  # type: ignore[arg-type]
            unit="um",
            **common,
        )
    return make_texture(
        p,
        kind="time",
        rate_hz=float(rate_hz),  # type: ignore[arg-type]
        unit=unit or "arb",
        **common,
    )


def _npy_fields(
    p: Path, arr: np.ndarray, names: tuple[str, ...]
) -> tuple[dict[str, str] | None, str, NDArray[np.float64], NDArray[np.float64]]:
    """(provenance, declared kind, axis, values) of a structured array written by :func:`save`."""
    fields = arr.dtype.fields
    assert fields is not None  # a structured array (checked by the caller)
    entry = fields[names[0]]
    title = entry[2] if len(entry) == 3 else None
    prov = parse_provenance(title) if isinstance(title, str) else None
    if names == _PROFILE_FIELDS:
        declared = "profile"
    elif names == _TIME_FIELDS:
        declared = "time"
    else:
        raise InputError(
            f"structured array with fields {names}; expected ('x_um', 'height_um') "
            "or ('t_s', 'value')",
            path=p,
        )
    for field_name in names:
        if arr.dtype[field_name].kind not in "fiu":
            raise InputError(f"field {field_name!r} has dtype {arr.dtype[field_name]}", path=p)
    axis = np.array(arr[names[0]], dtype=np.float64)
    values = np.array(arr[names[1]], dtype=np.float64)
    return prov, declared, axis, values


def _load_wav(p: Path, *, dx_um: float | None, rate_hz: float | None, name: str | None) -> Texture:
    from scipy.io import wavfile

    if dx_um is not None:
        raise InputError("a WAV file is a time signal; dx_um does not apply", path=p)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                fs, data = wavfile.read(p, mmap=True)
            except ValueError as exc:
                if "mmap" not in str(exc).lower():
                    raise
                fs, data = wavfile.read(p, mmap=False)
    except MemoryError:
        raise
    except Exception as exc:  # scipy's parser can fail in many ways on a malformed file
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a readable WAV file ({msg})", path=p) from None
    channels = 1 if data.ndim == 1 else int(data.shape[1])
    frames = int(data.shape[0])
    if frames == 0:
        raise InputError("no samples", path=p)
    if frames > MAX_SAMPLES:
        raise InputError(f"{frames} samples; the limit is {MAX_SAMPLES}", path=p)
    first = data if data.ndim == 1 else data[:, 0]
    kind = first.dtype.kind
    wav_dtype = str(first.dtype)
    if kind == "u":
        bits = first.dtype.itemsize * 8
        values = (np.asarray(first, dtype=np.float64) - 2.0 ** (bits - 1)) / 2.0 ** (bits - 1)
    elif kind == "i":
        values = np.asarray(first, dtype=np.float64) / 2.0 ** (first.dtype.itemsize * 8 - 1)
    elif kind == "f":
        values = np.array(first, dtype=np.float64)
    else:  # pragma: no cover - scipy only returns the kinds above
        raise InputError(f"unsupported WAV sample type {first.dtype}", path=p)
    del data, first
    if rate_hz is not None and float(rate_hz) != float(fs):
        raise InputError(f"the file's rate is {fs} Hz, but rate_hz={rate_hz!r} was given", path=p)
    meta = {"path": str(p), "format": "wav", "channels": channels, "wav_dtype": wav_dtype}
    return make_texture(
        p,
        values=values,
        kind="time",
        rate_hz=float(fs),
        name=name or p.stem,
        source=str(p),
        unit="full_scale",
        meta=meta,
    )


# ---------------------------------------------------------------------------------------------
# Saving
# ---------------------------------------------------------------------------------------------


def save(texture: Texture, path: str | os.PathLike[str]) -> Path:
    """Write a texture to ``.csv`` or ``.npy``, atomically (temp file + ``os.replace``).

    Parameters
    ----------
    texture : Texture
        A profile (heights in um) or a time signal.
    path : path-like
        ``.csv``: a ``# vibrotex <version> kind=... source=...`` provenance line, then
        ``x_um,height_um`` (profiles) or ``t_s,value_<unit>`` (time signals), values in
        shortest round-trip ``repr`` form (so :func:`load` gives back the same floats).
        ``.npy``: a structured array with fields ``x_um,height_um`` or ``t_s,value``
        (float64); the provenance line is the title of the first field, where numpy keeps it.

    Returns
    -------
    Path
        The path written. The axis column is ``i * dx_um`` or ``i / rate_hz``.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".npy"):
        raise InputError(
            f"cannot write {suffix or 'files without an extension'!r}; use .csv or .npy", path=p
        )
    if texture.kind == "profile" and texture.unit != "um":
        raise InputError(f"a profile must hold heights in um, not {texture.unit!r}", path=p)
    if not UNIT_RE.match(texture.unit):
        raise InputError(f"unit {texture.unit!r} must be letters, digits or _.^/-", path=p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"folder {str(parent)!r} does not exist", path=p)
    n = texture.n
    if texture.kind == "profile":
        axis = np.arange(n, dtype=np.float64) * float(texture.dx_um)  # type: ignore[arg-type]
        names = _PROFILE_FIELDS
        header = "x_um,height_um"
    else:
        axis = np.arange(n, dtype=np.float64) / float(texture.rate_hz)  # type: ignore[arg-type]
        names = _TIME_FIELDS
        header = f"t_s,value_{texture.unit}"
    prov = provenance_line(texture)

    def write(fh) -> None:
        if suffix == ".csv":
            fh.write(f"# {prov}\n{header}\n".encode())
            for start in range(0, n, 65536):  # in chunks: bounded memory for long signals
                a = axis[start : start + 65536].tolist()
                v = texture.values[start : start + 65536].tolist()
                fh.write("".join(f"{x!r},{y!r}\n" for x, y in zip(a, v, strict=True)).encode())
        else:
            dtype = np.dtype(
                {"names": list(names), "formats": ["<f8", "<f8"], "titles": [prov, None]}
            )
            rec = np.empty(n, dtype=dtype)
            rec[names[0]] = axis
            rec[names[1]] = texture.values
            np.save(fh, rec, allow_pickle=False)

    atomic_write(p, write)
    return p
