"""The detection procedures and psychometric functions against closed forms and an oracle.

- psi: the Weibull's value at threshold (g + (1 - g - l)(1 - 1/e)), the amplitude form of
  REFERENCES.md, and its closed-form inverse;
- the staircase: Levitt's rules step by step, and its convergence to 0.5^(1/n) correct;
- QUEST+: the expected entropy of a two-point grid by hand, and the posterior and choices of
  the ``questplus`` package (GPL-3, a test oracle only) on the same grid;
- the ML fit: expected counts of a known function give back its parameters exactly, and the
  profile-likelihood interval agrees with the Wald interval of the Fisher information.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.errors import InputError
from experiment.psychophysics.fit import fit_threshold
from experiment.psychophysics.observer import DetectionObserver, DetectionParams
from experiment.psychophysics.psychometric import (
    DB_TO_NEPER,
    Psychometric,
    amplitude_um,
    inverse,
    level_db,
    psi,
)
from experiment.psychophysics.questplus import QuestPlus, QuestPlusGrid, grid_range
from experiment.psychophysics.staircase import Staircase, StaircaseRule, levitt_target

# --------------------------------------------------------------------------- psi


def test_weibull_at_threshold_and_amplitude_form() -> None:
    g, lam, t, b = 0.5, 0.02, -20.0, 3.0
    assert psi(t, t, b, g, lam) == pytest.approx(g + (1 - g - lam) * (1 - math.exp(-1)))
    assert psi(t, t, b, g, lam, "logistic") == pytest.approx(g + (1 - g - lam) / 2)
    alpha = 10 ** (t / 20)
    a = np.geomspace(0.001, 10, 50)
    ref = g + (1 - g - lam) * (1 - np.exp(-((a / alpha) ** b)))  # REFERENCES.md
    assert np.allclose(psi(level_db(a), t, b, g, lam), ref, rtol=1e-12, atol=1e-15)
    assert psi(-np.inf, t, b, g, lam) == g  # no stimulus: the guess rate
    assert psi(np.inf, t, b, g, lam) == pytest.approx(1 - lam)


@settings(max_examples=60, deadline=None)
@given(
    p=st.floats(0.51, 0.97),
    t=st.floats(-60, 20),
    b=st.floats(0.6, 12),
    family=st.sampled_from(["weibull", "logistic"]),
)
def test_inverse_is_the_closed_form_inverse(p: float, t: float, b: float, family: str) -> None:
    x = inverse(p, t, b, 0.5, 0.02, family)
    assert float(psi(x, t, b, 0.5, 0.02, family)) == pytest.approx(p, abs=1e-9)


def test_psychometric_dataclass_and_dB() -> None:
    f = Psychometric(-10.0, 2.0, 0.5, 0.0)
    assert float(f.level_at(0.5 + 0.5 * (1 - math.exp(-1)))) == pytest.approx(-10.0)
    assert float(amplitude_um(level_db(0.25))) == pytest.approx(0.25)
    assert DB_TO_NEPER == pytest.approx(math.log(10) / 20)
    with pytest.raises(InputError):
        Psychometric(0.0, slope=-1.0)
    with pytest.raises(InputError):
        inverse(0.4, 0.0, 2.0, 0.5, 0.0)


# --------------------------------------------------------------------------- staircase


def test_levitt_targets() -> None:
    assert levitt_target(2) == pytest.approx(0.7071, abs=1e-4)
    assert levitt_target(3) == pytest.approx(0.7937, abs=1e-4)
    assert StaircaseRule(0.0).target_p == levitt_target(3)


def test_staircase_rules_step_by_step() -> None:
    s = Staircase(StaircaseRule(start_db=0.0, down=3, step_db=4.0, min_step_db=1.0))
    seen = []
    for ans in [True, True, True, True, True, True, False, True, True, True, False]:
        seen.append(s.level_db())
        s.update(ans)
    # down 4 after three correct, twice; the error at -8 reverses (a valley): the step halves
    # to 2 and the level goes up by it; three correct at -6 reverse again (a peak): step 1;
    # the error at -7 is the third reversal.
    assert seen == [0, 0, 0, -4, -4, -4, -8, -6, -6, -6, -7]
    assert s.reversals == [(-8.0, 4.0), (-6.0, 2.0), (-7.0, 1.0)]
    assert s.level_db() == -6.0 and s.step == 1.0
    # one reversal at the smallest step is too few: the last even number of all of them
    assert s.estimate_db() == pytest.approx(-6.5)


def test_staircase_clamps_and_stops() -> None:
    s = Staircase(StaircaseRule(start_db=5.0, max_db=6.0, max_trials=4, max_reversals=None))
    for _ in range(4):
        s.update(False)
    assert s.level_db() == 6.0 and s.finished
    s2 = Staircase(StaircaseRule(start_db=0.0, down=1, max_reversals=2, max_trials=100))
    for ans in [True, False, True]:
        s2.update(ans)
    assert s2.finished and len(s2.reversals) == 2


def test_staircase_converges_to_levitt_point() -> None:
    """The mean reversal level of 3-down 1-up sits near the 79.4 % point (closed form)."""
    f = Psychometric(threshold_db=-20.0, slope=3.0, guess=0.5, lapse=0.0)
    target = float(f.level_at(levitt_target(3)))
    rng = np.random.default_rng(5)
    estimates = []
    for _ in range(200):
        s = Staircase(
            StaircaseRule(-5.0, 3, 4.0, 1.0, max_trials=120, mean_of_last=10, max_reversals=None)
        )
        while not s.finished:
            s.update(bool(rng.random() < float(f.p(s.level_db()))))
        estimates.append(s.estimate_db())
    assert float(np.mean(estimates)) == pytest.approx(target, abs=0.6)
    # and it is not the threshold parameter itself (the 81.6 % point lies above the 79.4 %)
    assert target < -20.0


# --------------------------------------------------------------------------- QUEST+


def _grid(guess: tuple[float, ...] = (0.5,)) -> QuestPlusGrid:
    return QuestPlusGrid(
        grid_range(-40, 0, 1), (1.5, 3.0, 5.0), guess, (0.02,), grid_range(-45, 10, 1)
    )


def test_expected_entropy_of_two_points_by_hand() -> None:
    g = QuestPlusGrid((-20.0, -10.0), (3.0,), (0.5,), (0.0,), (-15.0,))
    q = QuestPlus(g)
    a, b = (float(psi(-15.0, t, 3.0, 0.5, 0.0)) for t in (-20.0, -10.0))
    eh = 0.0
    for la, lb in ((a, b), (1 - a, 1 - b)):
        pr = 0.5 * la + 0.5 * lb
        post = np.array([0.5 * la, 0.5 * lb]) / pr
        eh += pr * float(-(post * np.log(post)).sum())
    assert q.expected_entropy()[0] == pytest.approx(eh, rel=1e-12)


def test_questplus_learns_a_threshold() -> None:
    g = _grid()
    q = QuestPlus(g, g.gaussian_prior(-15.0, 10.0))
    truth = Psychometric(-28.0, 3.0, 0.5, 0.02)
    rng = np.random.default_rng(1)
    for _ in range(150):
        x = q.next_stimulus()
        q.update(x, bool(rng.random() < float(truth.p(x))))
    lo, hi = q.interval()
    assert lo < -28.0 < hi and hi - lo < 6.0
    assert q.mean() == pytest.approx(-28.0, abs=2.0)
    assert abs(sum(q.marginal("slope")[1]) - 1.0) < 1e-12


def test_questplus_against_the_questplus_package() -> None:
    """Same grid, prior and answers: the same posterior and the same next stimulus."""
    qp = pytest.importorskip("questplus")
    thr = np.arange(-40.0, 0.5, 1.0)
    slopes = np.array([1.5, 3.0, 5.0])
    stim = np.arange(-45.0, 10.5, 1.0)
    prior_t = np.exp(-0.5 * ((thr + 15.0) / 10.0) ** 2)
    prior_t /= prior_t.sum()
    oracle = qp.QuestPlus(
        stim_domain={"intensity": stim},
        param_domain={
            "threshold": thr,
            "slope": slopes,
            "lower_asymptote": 0.5,
            "lapse_rate": 0.02,
        },
        outcome_domain={"response": ["Correct", "Incorrect"]},
        prior={"threshold": prior_t, "slope": np.ones(3) / 3},
        func="weibull",
        stim_scale="dB",
    )
    g = _grid()
    ours = QuestPlus(g, g.gaussian_prior(-15.0, 10.0))
    truth = Psychometric(-25.0, 3.0, 0.5, 0.02)
    rng = np.random.default_rng(3)
    for _ in range(25):
        x_or = float(oracle.next_stim["intensity"])
        assert ours.next_stimulus() == pytest.approx(x_or)
        correct = bool(rng.random() < float(truth.p(x_or)))
        oracle.update(
            stim={"intensity": x_or}, outcome={"response": "Correct" if correct else "Incorrect"}
        )
        ours.update(x_or, correct)
    post_or = np.asarray(oracle.posterior).squeeze()  # (threshold, slope)
    assert np.allclose(ours.posterior.reshape(g.shape)[:, :, 0, 0], post_or, atol=1e-10)
    est = oracle.param_estimate
    assert ours.mean("threshold_db") == pytest.approx(float(est["threshold"]), abs=1e-8)
    assert ours.mean("slope") == pytest.approx(float(est["slope"]), abs=1e-8)


def test_catch_trials_teach_the_guess_rate() -> None:
    g = _grid(guess=(0.0, 0.05, 0.1, 0.2, 0.3))
    q = QuestPlus(g)
    rng = np.random.default_rng(2)
    for _ in range(200):
        q.update(-np.inf, bool(rng.random() < 0.2))
    vals, probs = q.marginal("guess")
    assert vals[int(np.argmax(probs))] == 0.2
    with pytest.raises(InputError):
        q.marginal("nope")


# --------------------------------------------------------------------------- ML fit


def test_fit_of_expected_counts_is_the_closed_form() -> None:
    """Binomial counts equal to n psi(x) are maximised exactly by psi's own parameters."""
    truth = Psychometric(threshold_db=-17.3, slope=2.7, guess=0.5, lapse=0.02)
    x = np.arange(-35.0, 0.0, 2.5)
    n = np.full(x.size, 40.0)
    fit = fit_threshold(x, n * truth.p(x), n, guess=0.5, lapse=0.02)
    assert fit.threshold_db == pytest.approx(-17.3, abs=0.01)
    assert fit.slope == pytest.approx(2.7, rel=0.01)
    assert fit.ci_low_db < -17.3 < fit.ci_high_db and not fit.ci_open
    logistic = Psychometric(-12.0, 4.0, 0.5, 0.02, "logistic")
    fit2 = fit_threshold(x, n * logistic.p(x), n, guess=0.5, lapse=0.02, family="logistic")
    assert fit2.threshold_db == pytest.approx(-12.0, abs=0.01)


def test_fit_interval_matches_the_fisher_information() -> None:
    """With many trials the profile interval is the Wald interval 1.96 sqrt((I^-1)_tt)."""
    t, b, g, lam = -20.0, 3.0, 0.5, 0.02
    x = np.arange(-32.0, -8.0, 2.0)
    n = np.full(x.size, 2000.0)
    p = psi(x, t, b, g, lam)
    # d psi / d t and d psi / d beta of the Weibull in dB, in closed form
    z = b * DB_TO_NEPER * (x - t)
    dfdz = np.exp(z - np.exp(z)) * (1 - g - lam)
    grad = np.stack([dfdz * (-b * DB_TO_NEPER), dfdz * DB_TO_NEPER * (x - t)])
    info = (grad * (n / (p * (1 - p)))) @ grad.T
    se = math.sqrt(np.linalg.inv(info)[0, 0])
    fit = fit_threshold(x, n * p, n, guess=g, lapse=lam)
    width = fit.ci_high_db - fit.ci_low_db
    assert width == pytest.approx(2 * 1.959964 * se, rel=0.08)


def test_fit_yes_no_with_catch_trials() -> None:
    truth = Psychometric(-25.0, 3.0, guess=0.1, lapse=0.02)
    x = np.concatenate([[-np.inf], np.arange(-40.0, -10.0, 3.0)])
    n = np.full(x.size, 200.0)
    fit = fit_threshold(x, n * truth.p(x), n, guess=None, lapse=0.02)
    assert fit.guess == pytest.approx(0.1, abs=0.005)
    assert fit.threshold_db == pytest.approx(-25.0, abs=0.1)


def test_fit_refuses_bad_input() -> None:
    with pytest.raises(InputError):
        fit_threshold([], [])
    with pytest.raises(InputError):
        fit_threshold([0.0, 1.0], [1.0, 2.0])
    with pytest.raises(InputError):
        fit_threshold([-np.inf], [1.0])


# --------------------------------------------------------------------------- observer


def test_detection_observer_is_seeded_and_follows_psi() -> None:
    curve = lambda f: -20.0 + 0.01 * f  # noqa: E731
    a = DetectionObserver("P01", 7, curve)
    b = DetectionObserver("P01", 7, curve)
    c = DetectionObserver("P02", 7, curve)
    assert a.own_threshold_db(250.0) == b.own_threshold_db(250.0) != c.own_threshold_db(250.0)
    t = a.own_threshold_db(80.0)
    p = DetectionParams()
    want = 0.5 + (1 - 0.5 - p.lapse) * (1 - math.exp(-1))
    assert a.p_positive(80.0, t, "2ifc") == pytest.approx(want)
    assert a.p_positive(80.0, -np.inf, "yesno") == pytest.approx(p.false_alarm)
    answers = [a.answer_2ifc(80.0, t, target=1, trial=i)[0] for i in range(1, 2001)]
    assert np.mean(np.array(answers) == 1) == pytest.approx(want, abs=0.03)
    assert a.answer_2ifc(80.0, t, target=1, trial=5) == b.answer_2ifc(80.0, t, target=1, trial=5)


def test_detection_observer_offsets_have_the_stated_spread() -> None:
    offs = [DetectionObserver(f"P{i}", 3, lambda f: 0.0).offset_db for i in range(2000)]
    assert np.mean(offs) == pytest.approx(0.0, abs=0.25)
    assert np.std(offs) == pytest.approx(DetectionParams().offset_sd_db, rel=0.06)


def test_vibrotex_never_imports_the_gpl_questplus_package() -> None:
    """questplus (GPL-3) is a test oracle only: no module of vibrotex imports it."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = [*(root / "experiment").rglob("*.py"), *(root / "analysis").rglob("*.py")]
    assert len(files) > 50
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            assert not any(n.split(".")[0] == "questplus" for n in names), path
