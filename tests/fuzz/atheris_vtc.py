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

    dirs = [a for a in sys.argv[1:] if not a.startswith("-")]
    for d in dirs:
        _seed(Path(d))
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
