"""Stimulus preparation benchmark: the shipped paper protocols, cold and warm (issue 3, sec. 5).

For each shipped ``protocols/okamoto2013-*.yaml`` (and the demo) it times

- ``cold``: :func:`experiment.session.stimuli.prepare` of every stimulus the protocol uses into an
  empty cache (encode, decode, display table, atomic cache writes synced once per batch; the textures
  are synthesised once per protocol object, before timing);
- ``warm``: the same call again (every entry found and checked by SHA-256; nothing encoded);
- ``schedule``: :func:`experiment.session.schedule.build_schedule` of one participant;
- baseline ``encode``: bare :func:`experiment.codec.pipeline.encode` of the same stimuli, no cache,
  no decode, no table, timed in the same run.

Ratios against the baseline are quoted, not absolute times: the machine is shared.
``--quick`` runs fewer repeats. Run ``python -m benchmarks.bench_stimuli [--quick] [--json]``.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .common import bench_parser, emit, fmt, markdown_table, provenance  # noqa: E402


def _time(fn: Any, repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def run(quick: bool) -> dict[str, Any]:
    """Time every shipped protocol; return the result object."""
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols
    from experiment.session.schedule import build_schedule
    from experiment.session.stimuli import prepare, stimulus_ids

    repeats = 2 if quick else 5
    rows = []
    for path in shipped_protocols().values():
        proto = load_protocol(path)
        if proto.task != "rating":  # a threshold task has no stimuli to prepare
            continue
        ids = stimulus_ids(proto)  # loads (synthesises) the textures once
        jobs = {}
        for c in proto.conditions:
            ref, comp = ids[c.id]
            jobs[ref] = (c.texture, c.reference_codec)
            jobs[comp] = (c.texture, c.codec)

        def bare_encode(jobs=jobs, proto=proto) -> None:
            for tex, kw in jobs.values():
                encode(proto.load_texture(tex), CodecParams(**kw))

        def cold(proto=proto) -> None:
            with tempfile.TemporaryDirectory() as d:
                prepare(proto, None, d)

        with tempfile.TemporaryDirectory() as d:
            prepare(proto, None, d)
            warm = _time(lambda proto=proto, d=d: prepare(proto, None, d), repeats)
        base = _time(bare_encode, repeats)
        cold_t = _time(cold, repeats)
        sched = _time(
            lambda proto=proto, ids=ids: build_schedule(proto, "P01", stimulus_ids=ids), repeats
        )
        rows.append(
            {
                "protocol": path.stem,
                "stimuli": len(jobs),
                "trials": proto.n_trials(),
                "cold_s": cold_t[0],
                "cold_min_s": cold_t[1],
                "warm_s": warm[0],
                "warm_min_s": warm[1],
                "encode_baseline_s": base[0],
                "encode_baseline_min_s": base[1],
                "schedule_s": sched[0],
                "cold_vs_encode": cold_t[0] / base[0] if base[0] > 0 else None,
                "warm_vs_cold": warm[0] / cold_t[0] if cold_t[0] > 0 else None,
            }
        )
    return {
        "benchmark": "stimuli",
        "provenance": provenance("stimuli"),
        "repeats": repeats,
        "protocols": rows,
    }


def report_markdown(r: dict[str, Any]) -> str:
    """The markdown report of a result object (also of one read back from its JSON)."""
    rows = [
        [
            p["protocol"],
            p["stimuli"],
            p["trials"],
            fmt(p["encode_baseline_s"]),
            fmt(p["cold_s"]),
            fmt(p["warm_s"]),
            fmt(p["schedule_s"]),
            f"{p['cold_vs_encode']:.2f} x",
            f"{p['warm_vs_cold']:.3f} x",
        ]
        for p in r["protocols"]
    ]
    return (
        "# Stimulus preparation benchmark\n\nMedian of "
        f"{r['repeats']} runs, seconds.\n\n"
        + markdown_table(
            [
                "protocol",
                "stimuli",
                "trials",
                "bare encode s",
                "cold prepare s",
                "warm prepare s",
                "schedule s",
                "cold / encode",
                "warm / cold",
            ],
            rows,
            align="lrrrrrrrr",
        )
        + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    args = bench_parser("bench_stimuli", __doc__.splitlines()[0]).parse_args(argv)
    r = run(args.quick)
    emit(r, report_markdown(r), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
