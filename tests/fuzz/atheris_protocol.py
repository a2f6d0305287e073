"""Coverage-guided fuzzing of the protocol loader with atheris (optional, long runs).

Run (``pip install atheris``; see docs/how-to/fuzzing.md)::

    python tests/fuzz/atheris_protocol.py -atheris_runs=100000 -rss_limit_mb=2048 out/fuzz/proto

The corpus folder is seeded with :func:`fuzz.crafted.protocol_seeds` (a valid protocol and
the hostile variants of issue 10) on the first run. Inputs are decoded as UTF-8 (invalid
bytes replaced) and loaded against a folder that holds the texture file the seeds name; a
ProtocolError of one line is a refusal, anything else a finding.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the fuzz package


def _seed(corpus: Path) -> None:
    from fuzz.crafted import protocol_seeds

    corpus.mkdir(parents=True, exist_ok=True)
    if not any(corpus.iterdir()):
        for i, text in enumerate(protocol_seeds()):
            (corpus / f"seed-{i:02d}.yaml").write_text(text)


def main() -> None:
    import atheris

    # coverage of vibrotex's own code only: the libraries below it are imported first
    import bitarray  # noqa: F401
    import numpy  # noqa: F401
    import scipy.fft  # noqa: F401
    import yaml  # noqa: F401

    with atheris.instrument_imports(include=["experiment"]):
        from fuzz.targets import load_protocol_text

    def one_input(data: bytes) -> None:
        load_protocol_text(data.decode("utf-8", "replace"))

    dirs = [a for a in sys.argv[1:] if not a.startswith("-")]
    for d in dirs:
        _seed(Path(d))
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
