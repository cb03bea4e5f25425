"""The factorial ANOVA against a direct statsmodels fit and against known effects."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from app.experiments.anova import fit

# known effects (high minus low) of a 2^4 design; "a:b" is the equal-minus-differ contrast
EFFECTS = {"a": 4.0, "b": -2.0, "c": 0.0, "d": 1.0, "a:b": 3.0}


def synthetic(reps: int = 4, noise: float = 0.5, seed: int = 1) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    levels = {"a": (3.0, 7.0), "b": (50.0, 100.0), "c": (1.0, 3.0), "d": (10.0, 20.0)}
    for combo in itertools.product((-1, 1), repeat=4):
        code = dict(zip("abcd", combo, strict=True))
        for _ in range(reps):
            y = 10.0 + sum(EFFECTS[f] / 2 * code[f] for f in "abcd")
            y += EFFECTS["a:b"] / 2 * code["a"] * code["b"] + rng.normal(0.0, noise)
            rows.append({f: levels[f][(code[f] + 1) // 2] for f in "abcd"} | {"y": y})
    return pd.DataFrame(rows)


def test_matches_a_direct_statsmodels_fit() -> None:
    frame = synthetic()
    terms = fit(frame, metric="y", factors=list("abcd"))
    coded = frame.copy()
    for f in "abcd":
        coded[f] = np.where(frame[f] == frame[f].min(), -1.0, 1.0)
    ref = anova_lm(smf.ols("y ~ (a + b + c + d)**2", data=coded).fit(), typ=2)
    assert len(terms) == 4 + 6
    for t in terms:
        row = ref.loc[t.term]
        assert pytest.approx(row["F"], rel=1e-9) == t.F
        assert t.p == pytest.approx(row["PR(>F)"], rel=1e-9, abs=1e-300)
        assert t.df_resid == ref.loc["Residual", "df"] == 64 - 1 - 10


def test_recovers_the_known_effects_and_their_significance() -> None:
    terms = {t.term: t for t in fit(synthetic(), metric="y", factors=list("abcd"))}
    for term, effect in EFFECTS.items():
        assert terms[term].effect == pytest.approx(effect, abs=0.3), term
    assert terms["a"].p < 1e-10 and terms["b"].p < 1e-10 and terms["a:b"].p < 1e-10
    assert terms["c"].p > 0.01
    assert terms["b:c"].p > 0.01


def test_effect_is_exactly_the_difference_of_means() -> None:
    frame = synthetic(noise=2.0, seed=3)
    terms = {t.term: t for t in fit(frame, metric="y", factors=list("abcd"))}
    hi = frame[frame["a"] == 7.0]["y"].mean()
    lo = frame[frame["a"] == 3.0]["y"].mean()
    assert terms["a"].effect == pytest.approx(hi - lo, rel=1e-12)
    same = (frame["a"] == 7.0) == (frame["b"] == 100.0)
    assert terms["a:b"].effect == pytest.approx(
        frame[same]["y"].mean() - frame[~same]["y"].mean(), rel=1e-12
    )


def test_power_of_a_term_and_the_repetitions_it_needs() -> None:
    """Plug-in power against the normal approximation it tends to, its limits, and the least
    repetitions: the very effects the design was built with."""
    from scipy import stats

    from app.experiments.anova import power, reps_for

    frame = synthetic(reps=4, noise=0.5)
    runs = len(frame)
    terms = {t.term: t for t in fit(frame, metric="y", factors=list("abcd"))}
    a, b, c = terms["a"], terms["b"], terms["c"]
    sigma = math.sqrt(a.sum_sq / a.F)
    # a large study: the t test's power is the normal one, Phi(ncp - z)
    big = 100_000
    ncp = a.effect / 2 / sigma * math.sqrt(big)
    assert power(a, fitted_runs=runs, runs=big, sign=+1) == pytest.approx(1.0)
    small = 4 * sigma / math.sqrt(big)  # an effect whose noncentrality is 2: about half hold
    want = float(stats.norm.sf(stats.norm.ppf(0.975) - 2.0))
    got = power(a, fitted_runs=runs, runs=big, sign=+1, effect=small)
    assert got == pytest.approx(want, abs=1e-3) and 0.2 < got < 0.8 and ncp > 100
    # no effect: the test's size, split between the two signs
    for n in (32, 640):
        assert power(a, fitted_runs=runs, runs=n, effect=0.0) == pytest.approx(0.05)
        assert power(a, fitted_runs=runs, runs=n, sign=-1, effect=0.0) == pytest.approx(0.025)
    # the repetitions: none for an effect the other way, more for a smaller effect
    assert reps_for([(b, +1)], fitted_runs=runs, cells=16) is None
    assert reps_for([(a, +1)], fitted_runs=runs, cells=16) == 2
    least = reps_for([(c, int(np.sign(c.effect)))], fitted_runs=runs, cells=16)
    assert least is not None and least > 2
    at = power(c, fitted_runs=runs, runs=16 * least, sign=int(np.sign(c.effect)))
    below = power(c, fitted_runs=runs, runs=16 * (least - 1), sign=int(np.sign(c.effect)))
    assert below < 0.8 <= at
