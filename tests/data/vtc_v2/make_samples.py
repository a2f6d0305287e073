"""How the .vtc version 2 samples here were made (kept for the record; not run by the tests).

Written with the version 2 codec (CODEC_VERSION "3", main at 134edb3, before the trend field
of version 3) from that checkout's own environment::

    cd <checkout of 134edb3> && .venv/bin/python <this file> <output directory>

``spectra.npz`` holds the spectra that codec decoded them to; ``manifest.json`` their sizes.
"""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

import experiment
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.textures import synthetic

CASES = {
    "wood-linear-L14-rans": ("wood", CodecParams("linear", 14, entropy="rans")),
    "wood-log-L10-auto": ("wood", CodecParams("log", 10)),
    "wood-linear-L14-full-auto": ("wood", CodecParams("linear", 14, skin_limit_hz=None)),
    "wood-perceptual-w0.1": ("wood", CodecParams("perceptual", step=0.1)),
    "wood-threshold+linear-b0-L14-auto": (
        "wood",
        CodecParams("threshold+linear", 14, shift_db=0.0),
    ),
    "wood-midtread-L8-huffman": (
        "wood",
        CodecParams("linear", 8, quantizer="midtread", entropy="huffman"),
    ),
}


def main(out: Path) -> None:
    manifest: dict = {"codec_version": experiment.CODEC_VERSION}
    spectra = {}
    for name, (tex, p) in CASES.items():
        enc = encode(synthetic(tex), p)
        assert enc.data[4] == 2
        (out / f"{name}.vtc").write_bytes(enc.data)
        dec = decode(enc.data)
        spectra[name] = dec.spectrum
        h = dec.header
        manifest[name] = {
            "bytes": len(enc.data),
            "k": int(h.k),
            "n": int(dec.texture.n),
            "entropy": h.entropy,
            "fill2": int(h.fill2),
            "texture": tex,
            "params": dataclasses.asdict(p),
        }
    np.savez(out / "spectra.npz", **spectra)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
