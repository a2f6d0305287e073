"""Coverage-guided fuzzing of the ``.vtc`` decoder with atheris (optional, long runs).

Run (``pip install atheris``; see docs/how-to/fuzzing.md)::

    python tests/fuzz/atheris_vtc.py -atheris_runs=1000000 -rss_limit_mb=2048 out/fuzz/vtc

The corpus folder is seeded with :func:`fuzz.crafted.vtc_seeds` (the crafted files of
issue 10 and valid encodings) on the first run. Every input is fed as is and, when it is long
enough, once more with a valid CRC-32, so that mutations reach the parser behind the CRC.
A target that returns is fine; any other exception, a crash or an input that takes more
memory than ``-rss_limit_mb`` is a finding (atheris writes it to ``crash-*``).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the fuzz package


def _seed(corpus: Path) -> None:
    from fuzz.crafted import vtc_seeds

    corpus.mkdir(parents=True, exist_ok=True)
    if not any(corpus.iterdir()):
        for i, data in enumerate(vtc_seeds()):
            (corpus / f"seed-{i:02d}.vtc").write_bytes(data)


def _structured(fdp) -> bytes:  # noqa: ANN001 - atheris.FuzzedDataProvider
    """A file written by the writer itself from fuzzed fields: every header value reaches
    the checks and the stream readers (the layout and the CRC are always right)."""
    import struct

    from experiment.codec import bitstream
    from fuzz.crafted import base_header

    n = (
        fdp.ConsumeIntInRange(1, 1 << 13)
        if fdp.ConsumeBool()
        else fdp.ConsumeIntInRange(1, 1 << 26)
    )
    k = fdp.ConsumeIntInRange(0, n + 1)
    fields = {
        "kind": fdp.PickValueInList(list(bitstream.KINDS)),
        "method": fdp.PickValueInList(list(bitstream.METHODS)),
        "quantizer": fdp.PickValueInList(list(bitstream.QUANTIZERS)),
        "entropy": fdp.PickValueInList(list(bitstream.ENTROPY)),
        "zeromap": fdp.PickValueInList(list(bitstream.ZEROMAPS)),
        "n": n,
        "k": k,
        "m": fdp.ConsumeIntInRange(0, k + 1),
        "levels": fdp.PickValueInList([0, 1, 2, 3, 14, 255, 256, 257, 4097, 65536, 65537]),
        "n_neg": fdp.ConsumeIntInRange(0, 300),
        "fill": fdp.ConsumeIntInRange(0, 300),
        "base": fdp.ConsumeFloat(),
        "step": fdp.ConsumeFloat(),
        "base2": fdp.ConsumeFloat(),
        "step2": fdp.ConsumeFloat(),
        "shift_db": fdp.ConsumeFloat() if fdp.ConsumeBool() else float("nan"),
    }
    zmap = fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 96))
    symbols = fdp.ConsumeBytes(fdp.remaining_bytes())
    try:
        return bitstream.pack(base_header(**fields), zmap, symbols)
    except (struct.error, ValueError):
        return b""


def main() -> None:
    import atheris

    # coverage of vibrotex's own code only: the libraries below it are imported first
    import bitarray  # noqa: F401
    import numpy  # noqa: F401
    import scipy.fft  # noqa: F401
    import yaml  # noqa: F401

    with atheris.instrument_imports(include=["experiment"]):
        from fuzz.targets import decode_vtc, resign

    def one_input(data: bytes) -> None:
        decode_vtc(data)
        if len(data) > 8:
            decode_vtc(resign(data[:-4]))
        decode_vtc(_structured(atheris.FuzzedDataProvider(data)))

    dirs = [a for a in sys.argv[1:] if not a.startswith("-")]
    for d in dirs:
        _seed(Path(d))
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
