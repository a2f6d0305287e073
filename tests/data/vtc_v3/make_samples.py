"""How the .vtc version 3 perceptual samples here were made (kept for the record; not run by
the tests).

Written with the version 3 codec (CODEC_VERSION "4", main at dbede04, before the perceptual
side section's coded length K_c and energy codes of version 4) from an export of that commit::

    git archive dbede04 | tar -x -C <dir> && PYTHONPATH=<dir> python <this file> <output dir>

``spectra.npz`` holds the spectra that codec decoded them to; ``manifest.json`` their sizes.
"""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

import experiment
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.textures import Texture, synthetic


def _time_signal() -> Texture:
    """A 1 s time signal at 10 kHz whose level changes: the perceptual envelope is used."""
    rng = np.random.default_rng(3)
    t = np.arange(10000) / 10000.0
    x = rng.standard_normal(t.size) * (0.2 + np.abs(np.sin(2 * np.pi * 1.5 * t)))
    return Texture(values=x, kind="time", rate_hz=10000.0, unit="m/s^2", name="noise")


CASES = {
    "wood-perceptual-w2-full": (
        lambda: synthetic("wood"),
        CodecParams("perceptual", step=2.0, skin_limit_hz=None),
    ),
    "leather-perceptual-w0.5": (lambda: synthetic("leather"), CodecParams("perceptual", step=0.5)),
    "noise-time-perceptual-w0.3": (
        _time_signal,
        CodecParams("perceptual", step=0.3, skin_limit_hz=None),
    ),
}


def main(out: Path) -> None:
    manifest: dict = {"codec_version": experiment.CODEC_VERSION}
    spectra = {}
    for name, (make, p) in CASES.items():
        enc = encode(make(), p)
        assert enc.data[4] == 3
        (out / f"{name}.vtc").write_bytes(enc.data)
        dec = decode(enc.data)
        spectra[name] = dec.spectrum
        h = dec.header
        manifest[name] = {
            "bytes": len(enc.data),
            "k": int(h.k),
            "n": int(dec.texture.n),
            "entropy": h.entropy,
            "envelope": bool(dec.side is not None and dec.side.has_envelope),
            "params": dataclasses.asdict(p),
        }
    np.savez_compressed(out / "spectra.npz", **spectra)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
