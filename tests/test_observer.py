"""The simulated participant: closed forms, determinism, and recovery of its acceptable level."""

from __future__ import annotations

import io
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_runner_fakes import FakeDisplay, make_trials

from experiment.codec import dct
from experiment.codec.textures import Texture
from experiment.session.observer import (
    Observer,
    ObserverParams,
    band_differences,
    expected_rating,
    felt,
    perceived_difference,
)

N, DX, V = 2000, 0.5, 50.0  # f_k = V k / (2 N DX) = 25 k Hz
#: The two-channel model of the first version, with the shipped curve as it is: the closed
#: forms of steps 2-5 below are written for it.
CH = ObserverParams(model="channels", pooling_p=4.0, threshold_offset_db=0.0)


def _tone(amps: dict[int, float]) -> Texture:
    """A profile whose DCT has the given peak amplitudes (um) at components k."""
    c = np.zeros(N)
    for k, a in amps.items():
        c[k] = a / math.sqrt(2.0 / N)
    return Texture(dct.idct(c), dx_um=DX)


def _flat(db: float):
    return lambda f: np.full_like(np.asarray(f, dtype=float), db)


LOW = _flat(-300.0)  # every component is felt; the floor is negligible


def test_identical_pair_has_zero_difference():
    x = _tone({4: 2.0, 10: 0.5, 30: 0.3})
    assert perceived_difference(x, x) == 0.0
    assert Observer("P01").expected(x, x) == pytest.approx(expected_rating(0.0))


def test_one_weber_fraction_in_one_band_is_one_jnd():
    """d_b = |ln(E'/E)| / ln(1 + w): scaling a single tone by (1 + w) gives D = 1 exactly."""
    p = ObserverParams()
    ref = _tone({10: 1.0})  # 250 Hz
    for w in (0.1, 0.15, 0.2):
        other = _tone({10: 1.0 + w})
        for params in (ObserverParams(weber_fraction=w), replace(CH, weber_fraction=w)):
            # far above threshold, where the float64 round-off of the other components is
            # far below it too (half-octave bands keep that round-off in bands of its own)
            d = perceived_difference(ref, other, params=params, threshold_db=_flat(-160.0))
            assert d == pytest.approx(1.0, rel=1e-9)
    three = _tone({10: (1.0 + p.weber_fraction) ** 3})
    assert perceived_difference(ref, three, threshold_db=_flat(-160.0)) == pytest.approx(3.0)


def test_uniform_scaling_pools_over_bands_with_minkowski_p():
    """s in every band: d_b = ln s / ln(1+w) in each; D = d (n_bands)^(1/p)."""
    ks = [2, 4, 8, 16, 32]  # 50, 100, 200, 400, 800 Hz: five octave bands
    ref = _tone({k: 1.0 for k in ks})
    s = 1.3
    other = _tone({k: s for k in ks})
    p = ObserverParams(model="octaves")
    _, d_b = band_differences(ref, other, params=p, threshold_db=LOW)
    assert np.count_nonzero(d_b) == 5
    np.testing.assert_allclose(d_b[d_b > 0], math.log(s) / math.log1p(p.weber_fraction), rtol=1e-9)
    d = perceived_difference(ref, other, params=p, threshold_db=LOW)
    assert d == pytest.approx(math.log(s) / math.log1p(p.weber_fraction) * 5 ** (1 / p.pooling_p))
    # the default two-channel model: 50..800 Hz all lie in the Pacinian channel (> 40 Hz)
    c = CH
    _, d_c = band_differences(ref, other, params=c, threshold_db=LOW)
    np.testing.assert_allclose(d_c, [0.0, math.log(s) / math.log1p(c.weber_fraction)], rtol=1e-9)
    low = _tone({1: 1.0, 8: 1.0})  # 25 Hz (non-Pacinian) and 200 Hz (Pacinian)
    _, d_2 = band_differences(low, _tone({1: s, 8: s}), params=c, threshold_db=LOW)
    np.testing.assert_allclose(d_2, math.log(s) / math.log1p(c.weber_fraction), rtol=1e-9)
    assert perceived_difference(
        low, _tone({1: s, 8: s}), params=c, threshold_db=LOW
    ) == pytest.approx(math.log(s) / math.log1p(c.weber_fraction) * 2 ** (1 / c.pooling_p))


def test_channels_sum_sub_threshold_components():
    """Sensation-weighted energy: E = sqrt(1 + sum (A/T)^2) per channel (closed form)."""
    t_db = -20.0  # T = 0.1 um everywhere
    ks = list(range(4, 36))  # 100..875 Hz, all in the Pacinian channel
    ref = _tone({k: 0.05 for k in ks})  # each component at half the threshold
    gone = _tone({4: 1e-9})
    e = math.sqrt(1 + len(ks) * 0.5**2)
    w = CH.weber_fraction
    assert perceived_difference(ref, gone, params=CH, threshold_db=_flat(t_db)) == pytest.approx(
        math.log(e) / math.log1p(w), rel=1e-6
    )
    # the octave model ignores them: nothing above threshold, nothing felt
    octv = replace(CH, model="octaves")
    assert perceived_difference(ref, gone, params=octv, threshold_db=_flat(t_db)) < 0.05


def test_sub_threshold_components_are_not_felt():
    ref = _tone({10: 0.01})
    other = _tone({10: 0.05})  # 5x, but both below a 0 dB (1 um) threshold
    for params in (CH, ObserverParams(threshold_offset_db=0.0)):
        d = perceived_difference(ref, other, params=params, threshold_db=_flat(0.0))
        assert d == pytest.approx(0.0, abs=0.05)
        # above threshold in one of the two textures: it counts
        loud = _tone({10: 3.0})
        assert perceived_difference(ref, loud, params=params, threshold_db=_flat(0.0)) > 5


def test_outside_the_skin_band_is_not_felt():
    ref = _tone({10: 1.0, 60: 1.0})  # 250 Hz and 1500 Hz
    other = _tone({10: 1.0, 60: 5.0})
    for params in (CH, ObserverParams()):
        d = perceived_difference(ref, other, params=params, threshold_db=_flat(-160.0))
        assert d == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(a=st.floats(0.2, 5.0), b=st.floats(0.2, 5.0), k=st.integers(2, 38))
def test_difference_is_symmetric_and_monotone(a, b, k):
    x, y = _tone({k: a, 3: 1.0}), _tone({k: b, 3: 1.0})
    d1 = perceived_difference(x, y, threshold_db=_flat(-20.0))
    assert d1 == pytest.approx(perceived_difference(y, x, threshold_db=_flat(-20.0)), abs=1e-9)
    z = _tone({k: b * 1.5 if b >= a else b / 1.5, 3: 1.0})
    assert perceived_difference(x, z, threshold_db=_flat(-20.0)) >= d1 - 1e-9


def test_expected_rating_matches_monte_carlo():
    """The closed form sum_j Phi((S - c_j)/sigma), S = (D/D0)^gamma, against 4000 trials."""
    params = ObserverParams(gain_sd=0.0, bias_sd=0.0)
    ref = _tone({10: 1.0})
    for s in (1.0, 1.6, 1.9, 2.2):  # D = ln s / ln 1.15: 0 .. 5.6 JND, S = 0 .. 2.3
        other = _tone({10: s})
        obs = Observer("MC", seed=5, params=params, threshold_db=LOW)
        d = obs.difference(ref, other)
        ratings = np.array([obs.rate(ref, other, trial=t, key="k")[0] for t in range(4000)])
        se = ratings.std(ddof=1) / math.sqrt(ratings.size) + 1e-3
        assert abs(ratings.mean() - expected_rating(d, params=params)) < 4 * se, (s, d)
        assert obs.expected(ref, other) == pytest.approx(expected_rating(d, params=params))
        assert felt(d, params) == pytest.approx((d / params.d0_jnd) ** params.transducer_exponent)


def test_deterministic_and_individual():
    ref, other = _tone({10: 1.0}), _tone({10: 1.25})
    a = [Observer("P01", seed=3, threshold_db=LOW).rate(ref, other, trial=t) for t in range(20)]
    b = [Observer("P01", seed=3, threshold_db=LOW).rate(ref, other, trial=t) for t in range(20)]
    assert a == b
    gains = {Observer(f"P{i:02d}", seed=3).gain for i in range(10)}
    assert len(gains) == 10
    state = np.random.get_state()[1].copy()  # noqa: NPY002 - checking the legacy global
    Observer("P01", seed=3, threshold_db=LOW).rate(ref, other, trial=1)
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002


def test_bad_parameters_are_one_line_errors():
    from experiment.errors import InputError

    with pytest.raises(InputError, match="weber_fraction"):
        ObserverParams(weber_fraction=1.5)
    with pytest.raises(InputError, match="criteria"):
        ObserverParams(criteria=(1.0, 0.5, 2.0))


def test_default_curve_and_real_textures():
    """With the shipped curve and a synthetic wood texture: identical -> 0, coarse -> large."""
    from experiment.codec.textures import synthetic

    wood = synthetic("wood", seed=1)
    obs = Observer("P01")
    assert obs.difference(wood, wood) == 0.0
    from experiment.codec.pipeline import CodecParams, decode, encode

    coarse = decode(encode(wood, CodecParams("linear", 4)).data).texture  # 12.5 % of the size
    assert obs.detectable(wood, coarse)
    fine = decode(encode(wood, CodecParams("linear", 256)).data).texture
    assert not obs.detectable(wood, fine)


def _one_sided_acceptable(method, alpha: float = 0.05, correction: str = "holm"):
    """The paper rule on one-sided p's of the analysis's own t statistics.

    An analysis that tests one-sided already (``settings.alternative == "greater"``) gives
    its paper rule as it is; an older two-sided one gives t and df, and the one-sided p is
    P(T_df > t).
    """
    from scipy import stats

    from analysis.acceptable import LevelEvidence, paper_rule
    from analysis.multicomp import adjust

    conds = list(method.conditions)
    p = [float(stats.t.sf(c.test.t, c.test.df)) for c in conds]
    evidence = [
        LevelEvidence(c.condition, c.label, c.levels, c.shift_db, c.data_size_ratio, pa, 1.0)
        for c, pa in zip(conds, adjust(p, correction), strict=True)
    ]
    return paper_rule(method.texture, method.method, evidence, alpha)


def _run_sessions(tmp_path, stims, ids, participants, reps, seed=11, **observer):
    """Sessions of simulated participants through the real runner and storage."""
    from experiment.session.plan import SessionPlan
    from experiment.session.responses import SimulatedResponses
    from experiment.session.runner import SessionRunner
    from experiment.session.storage import Storage, dataset_description

    class S:
        def __init__(self, tex):
            self.table, self.texture = object(), tex

    stimuli = {k: S(v) for k, v in stims.items()}
    storage = Storage(tmp_path)
    storage.ensure_dataset(dataset_description("recovery"))
    for i in range(1, participants + 1):
        pid = f"P{i:02d}"
        trials = make_trials(ids, reps=reps, practice=0, subject=pid, study="recovery")
        obs = Observer(pid, seed=seed, **observer)
        resp = SimulatedResponses(rate=lambda t, s, o=obs: o.rate(*s, trial=t["trial"]))
        meta = {
            "status": "running",
            "analysis": {"alpha": 0.05, "correction": "holm", "equivalence_margin": 0.5},
        }
        writer = storage.create_session("recovery", pid, 1, meta)
        plan = SessionPlan(
            study="recovery",
            subject=pid,
            session=1,
            trials=tuple(trials),
            stimulus_s=0.0,
            isi_s=0.0,
            iti_s=0.0,
            break_s=0.0,
        )
        log: list = []
        runner = SessionRunner(
            plan,
            stimuli,
            FakeDisplay(log),
            lambda log=log: FakeDisplay(log),
            resp,
            writer,
            out=io.StringIO(),
            heartbeat_s=0.001,
        )
        assert runner.run().status == "completed"
        writer.write_metadata(status="completed")
        writer.close()


def test_analysis_recovers_the_implied_acceptable_level(tmp_path):
    """Sessions of simulated participants -> real storage -> analysis -> the model's level.

    Levels L14..L8 are tones with felt differences S = 0, 0.02, 1 and 3 (D = D0 S^(1/gamma)):
    the model's decision (one-sided paired t-test, Holm, paper rule, 10 participants, 3
    repetitions and 3 control pairs) implies L12, and the analysis of the sessions must find
    it.
    """
    from analysis.load import load_dataset
    from analysis.summary import summarize
    from experiment.session.detection import Design

    p = ObserverParams()
    ref = _tone({10: 1.0})
    stims = {f"{0:016x}": ref}
    for i, s in enumerate([0.0, 0.02, 1.0, 3.0], start=1):
        d = p.d0_jnd * s ** (1 / p.transducer_exponent)
        stims[f"{i:016x}"] = _tone({10: (1 + p.weber_fraction) ** d})
    ids = list(stims)
    levels = [(f"L{L}", stims[ids[i + 1]]) for i, L in enumerate([14, 12, 10, 8])]
    design = Design(participants=10, repetitions=3, controls=3)
    model = Observer("model", threshold_db=LOW)
    assert model.implied_acceptable(ref, levels, design) == "L12"
    assert [model.detectable(ref, t, design) for _, t in levels] == [False, False, True, True]
    _run_sessions(tmp_path, stims, ids, participants=10, reps=3, threshold_db=LOW)
    result = summarize(load_dataset(tmp_path))
    (method,) = [m for m in result.methods if m.method == "linear"]
    assert _one_sided_acceptable(method).levels == 12
    assert json.dumps(method.paper.as_dict())  # JSON-able


def test_detectable_is_the_analysis_decision():
    """detectable <=> predicted one-sided p < alpha <=> power >= 1/2, for any design."""
    from experiment.session import detection
    from experiment.session.observer import rating_model

    p = ObserverParams()
    model = Observer("m", threshold_db=LOW)
    ref = _tone({10: 1.0})
    for n, reps, controls in ((6, 2, 2), (8, 4, 8), (20, 3, 4)):
        design = detection.Design(participants=n, repetitions=reps, controls=controls)
        for d in np.linspace(0.5, 6.0, 12):
            other = _tone({10: (1 + p.weber_fraction) ** d})
            s = felt(model.difference(ref, other), p)
            pw = detection.power(s, rating_model(p), design)
            assert model.detectable(ref, other, design) == (pw >= 0.5), (n, d, pw)


def test_implied_acceptable_is_the_analysis_rule_on_predicted_p():
    """The model's level is what analysis.acceptable.paper_rule makes of its adjusted p's."""
    from analysis.acceptable import LevelEvidence, paper_rule
    from analysis.multicomp import adjust
    from experiment.session import detection

    p = ObserverParams()
    m = detection.RatingModel(p.criteria, p.noise_sd, p.bias_sd, p.gain_sd)
    rng = np.random.default_rng(4)
    for _ in range(40):
        felts = np.sort(rng.uniform(0, 1.5, rng.integers(1, 7)))  # milder first
        design = detection.Design(participants=int(rng.integers(3, 20)))
        index, pp, adj = detection.implied_level(list(felts), m, design)
        np.testing.assert_allclose(adj, adjust(pp, "holm"))
        ev = [
            LevelEvidence(f"c{i}", f"c{i}", None, None, 1 - i / 10, a, 1.0)
            for i, a in enumerate(adj)
        ]
        rule = paper_rule("t", "m", ev, 0.05)
        assert index == (None if rule.condition is None else int(rule.condition[1:]))


def test_closed_form_power_and_p_against_simulated_t_tests():
    """mu_d, sigma_d exactly; the median p and the power of scipy's one-sided t-test on
    simulated studies (an independent simulation of the rating model)."""
    from scipy import stats

    from experiment.session import detection

    p = ObserverParams()
    m = detection.RatingModel(p.criteria, p.noise_sd, p.bias_sd, p.gain_sd)
    rng = np.random.default_rng(7)
    design = detection.Design(participants=8, repetitions=4, controls=8)
    reps, n = 6000, 8
    for s in (0.1, 0.3, 0.6):
        g = np.exp(rng.normal(0, p.gain_sd, (reps, n)))
        b = rng.normal(0, p.bias_sd, (reps, n))

        def mean_rating(felt_s, k, g=g, b=b):
            psi = (g * felt_s + b)[..., None] + rng.normal(0, p.noise_sd, (reps, n, k))
            return sum((psi > c) for c in p.criteria).mean(axis=-1)

        d = mean_rating(s, 4) - mean_rating(0.0, 8)
        mu, sd = detection.difference_moments(s, m, design)
        assert d.mean() == pytest.approx(mu, abs=4 * d.std() / math.sqrt(d.size))
        assert d.std(ddof=1) == pytest.approx(sd, rel=0.03)
        with np.errstate(invalid="ignore", divide="ignore"):
            pv = stats.ttest_1samp(d, 0.0, axis=1, alternative="greater").pvalue
        # all differences equal: significant if positive, as the analysis's zero-variance case
        pv = np.where(np.isnan(pv), np.where(d.mean(axis=1) > 0, 0.0, 1.0), pv)
        assert np.median(pv) == pytest.approx(detection.predicted_p(s, m, design), rel=0.15)
        assert np.mean(pv < 0.05) == pytest.approx(detection.power(s, m, design), abs=0.07)
        rate, _ = detection.simulate_family([s], m, design, replicates=4000, seed=3)
        assert rate[0] == pytest.approx(np.mean(pv < 0.05), abs=0.04)


def test_only_the_band_model_grows_as_the_quantizer_coarsens():
    """The docs' reason for the default model: on the sandpaper of the shipped protocol the
    two-channel D is not monotone in L (with the shipped anchor or the curve unshifted),
    the half-octave bands' D is."""
    from experiment.codec.pipeline import CodecParams, decode, encode
    from experiment.codec.textures import synthetic

    tex = synthetic("sandpaper", seed=2)
    ref = decode(encode(tex, CodecParams("none", skin_limit_hz=None)).data).texture
    levels = (14, 12, 10, 8, 6, 4)
    comp = [
        decode(encode(tex, CodecParams("linear", n, skin_limit_hz=None)).data).texture
        for n in levels
    ]

    def ds(params: ObserverParams) -> dict[int, float]:
        o = Observer("P01", params=params)
        return {n: o.difference(ref, c) for n, c in zip(levels, comp, strict=True)}

    bands = list(ds(ObserverParams()).values())
    assert all(b > a for a, b in zip(bands[:-1], bands[1:], strict=True))
    shipped = ds(ObserverParams(model="channels"))
    assert shipped[6] < shipped[8]
    unshifted = ds(ObserverParams(model="channels", threshold_offset_db=0.0))
    assert unshifted[8] < unshifted[10]


def test_one_jnd_is_a_strict_criterion_for_the_simulated_participant():
    """The rate-quality benchmark calls D < 1 undetectable: a criterion stricter than the
    model's own t-test (the scientific audit: the docs said D >= 1 was what its ratings let a
    t-test find). At D = 1 the predicted p is at chance and the power at alpha; only near
    D_0 does a t-test find the difference."""
    from experiment.session import detection
    from experiment.session.detection import DEFAULT_DESIGN
    from experiment.session.observer import ObserverParams, felt, rating_model

    params = ObserverParams()
    model = rating_model(params)

    def p_of(d):
        return detection.predicted_p(felt(d, params), model, DEFAULT_DESIGN)

    assert p_of(1.0) > 0.45 and p_of(0.999) >= p_of(1.0)
    assert p_of(2.0) > DEFAULT_DESIGN.alpha
    assert p_of(params.d0_jnd) < DEFAULT_DESIGN.alpha  # near D_0 it is found
