"""experiment.codec.scorer against experiment.codec.metrics.objective_quality (vibromaf's own
ST-SIM and SPQI, run in full for every pair): the same numbers, exactly, and the same None
and reasons where a signal cannot be scored."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import metrics
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.scorer import Scorer
from experiment.codec.textures import Texture

pytestmark = pytest.mark.skipif(
    not metrics.available(), reason="needs the optional extra vibrotex[metrics] (vibromaf)"
)


def _profile(values, dx_um=0.5) -> Texture:
    return Texture(values=np.asarray(values, float), kind="profile", dx_um=dx_um, name="t")


def test_shipped_protocol_stimuli_score_exactly_as_objective_quality():
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols

    proto = load_protocol(shipped_protocols()["okamoto2013-wood"])
    scored = 0
    scorers: dict[float, Scorer] = {}
    for c in proto.conditions:
        if c.codec["method"] == "none":
            continue
        x, p = proto.load_texture(c.texture), CodecParams(**c.codec)
        d = decode(encode(x, p).data).texture
        s = scorers.setdefault(p.velocity_mm_s, Scorer(x, p.velocity_mm_s))
        want = metrics.objective_quality(x, d, p.velocity_mm_s)
        assert s.score(d) == want
        scored += want.stsim is not None
    assert scored >= 8


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([4000, 9000, 20000]),
    noise=st.sampled_from([0.0, 1e-3, 0.1, 1.0, -1.0]),
    velocity=st.sampled_from([10.0, 50.0, 137.0]),
    kind=st.sampled_from(["profile", "time"]),
)
def test_random_pairs_score_exactly_as_objective_quality(seed, n, noise, velocity, kind):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(size=n))
    y = -x if noise == -1.0 else x + noise * rng.normal(size=n) * np.std(x)
    if kind == "profile":
        a, b = _profile(x), _profile(y)
    else:
        a = Texture(values=x, kind="time", rate_hz=10000.0, name="t")
        b = Texture(values=y, kind="time", rate_hz=10000.0, name="t")
    want = metrics.objective_quality(a, b, velocity)
    assert Scorer(a, velocity).score(b) == want
    if noise == 0.0 and not want.reason:  # identical (and long enough to score)
        assert want.stsim == 1.0 and want.spqi == 1.0


def test_a_batch_scores_each_signal_as_it_alone():
    """score_many of a mixed batch (decodings of every level, an identical copy, a wrong
    length, a sign flip) equals score of each, exactly: the batch only shares overhead."""
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols

    proto = load_protocol(shipped_protocols()["okamoto2013-sandpaper"])
    x = proto.load_texture(proto.conditions[0].texture)
    batch = [x, _profile(-x.values), _profile(x.values[:5000])]
    for c in proto.conditions:
        if c.codec["method"] != "none":
            batch.append(decode(encode(x, CodecParams(**c.codec)).data).texture)
    s = Scorer(x, 50.0)
    got = s.score_many(batch)
    assert got == [s.score(d) for d in batch]
    assert got == [metrics.objective_quality(x, d, 50.0) for d in batch]
    assert got[0] == metrics.Quality(1.0, 1.0) and got[2].stsim is None
    assert sum(q.stsim is not None for q in got) >= 10
    assert s.score_many([]) == []


def test_unscorable_signals_give_the_same_reasons():
    short = _profile(np.sin(np.arange(300)))  # 300 samples at 100 kHz: 24 at 8 kHz
    assert Scorer(short).score(short) == metrics.objective_quality(short, short)
    assert Scorer(short).score(short).reason.startswith("signal too short")
    zero = _profile(np.zeros(20000))
    assert Scorer(zero).score(zero) == metrics.objective_quality(zero, zero)
    x = _profile(np.sin(np.arange(20000) / 7.0))
    other = _profile(np.sin(np.arange(10000) / 7.0))
    assert Scorer(x).score(other) == metrics.objective_quality(x, other)
    assert Scorer(x).score(other).stsim is None
