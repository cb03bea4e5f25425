"""n-way ANOVA of a two-level factorial: main effects and two-way interactions.

Each factor is coded -1 (low) / +1 (high) and the model ``y ~ (x1 + ... + xk)**2`` is fitted by
ordinary least squares (statsmodels ``ols``) and tested with ``anova_lm(typ=2)``. In a balanced
2^k design the coded columns are orthogonal, so type-II sums of squares equal the sequential ones
and every term's F and p are the textbook ones.

The effect of a main term is mean(y | high) - mean(y | low). The effect of an interaction a:b is
the usual factorial contrast: mean(y where a and b are at the same level) minus mean(y where they
differ). Both are twice the regression coefficient of their coded column.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True, slots=True)
class Term:
    metric: str
    term: str  # "f_max" or "f_max:xi_s"
    F: float
    p: float
    effect: float
    df: float
    df_resid: float
    sum_sq: float

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def coded(frame: pd.DataFrame, factors: Sequence[str], lows: Mapping[str, object]) -> pd.DataFrame:
    """The factor columns as -1 (the low level) / +1 (anything else)."""
    out = pd.DataFrame(index=frame.index)
    for f in factors:
        out[f] = np.where(frame[f] == lows[f], -1.0, 1.0)
    return out


def fit(
    frame: pd.DataFrame,
    *,
    metric: str,
    factors: Sequence[str],
    lows: Mapping[str, object] | None = None,
    interactions: bool = True,
) -> list[Term]:
    """The ANOVA table of one metric over two-level ``factors`` (rows with NaN dropped)."""
    if lows is None:
        lows = {f: min(frame[f].unique()) for f in factors}
    data = coded(frame, factors, lows)
    names = {f: f"x{i}" for i, f in enumerate(factors)}  # formula-safe column names
    data = data.rename(columns=names)
    data["y"] = pd.to_numeric(frame[metric], errors="coerce").astype(float)
    data = data.dropna()
    if len(data) < 2:
        return []
    rhs = " + ".join(names.values())
    formula = f"y ~ ({rhs})**2" if interactions and len(factors) > 1 else f"y ~ {rhs}"
    # statsmodels takes seconds to import: a server that never fits a model does not pay for it
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    with warnings.catch_warnings():
        # a metric with no variance (e.g. zero assistance everywhere) gives NaN F: that is data
        warnings.simplefilter("ignore")
        model = smf.ols(formula, data=data).fit()
        table = anova_lm(model, typ=2)
    back = {v: k for k, v in names.items()}
    terms: list[Term] = []
    pairs = list(itertools.combinations(factors, 2)) if interactions else []
    for parts in [(f,) for f in factors] + pairs:
        key = ":".join(names[p] for p in parts)
        if key not in table.index:
            continue
        contrast = np.prod([data[names[p]] for p in parts], axis=0)
        y = data["y"].to_numpy()
        hi, lo = y[contrast > 0], y[contrast < 0]
        effect = float(hi.mean() - lo.mean()) if len(hi) and len(lo) else math.nan
        row = table.loc[key]
        terms.append(
            Term(
                metric=metric,
                term=":".join(back[names[p]] for p in parts),
                F=_num(row["F"]),
                p=_num(row["PR(>F)"]),
                effect=effect,
                df=_num(row["df"]),
                df_resid=_num(table.loc["Residual", "df"]),
                sum_sq=_num(row["sum_sq"]),
            )
        )
    return terms


def _num(v: object) -> float:
    x = float(v)  # type: ignore[arg-type]
    return x if math.isfinite(x) else math.nan


def table(
    frame: pd.DataFrame,
    *,
    metrics: Sequence[str],
    factors: Sequence[str],
    lows: Mapping[str, object] | None = None,
) -> list[Term]:
    """The ANOVA of every metric, concatenated."""
    out: list[Term] = []
    for m in metrics:
        out += fit(frame, metric=m, factors=factors, lows=lows)
    return out


def cell_means(frame: pd.DataFrame, *, metric: str, a: str, b: str) -> dict[str, float]:
    """Mean of ``metric`` in the four cells of factors a x b, keyed "a=LEVEL,b=LEVEL"."""
    out: dict[str, float] = {}
    for (la, lb), grp in frame.groupby([a, b]):
        out[f"{a}={la},{b}={lb}"] = float(pd.to_numeric(grp[metric], errors="coerce").mean())
    return out


def power(
    term: Term,
    *,
    fitted_runs: int,
    runs: int,
    sign: int = 0,
    alpha: float = 0.05,
    effect: float | None = None,
) -> float:
    """The chance that ``term``'s test is significant (and, with ``sign`` +1 or -1, that its
    effect has that sign) in the same balanced design at ``runs`` runs, if the true effect is
    ``effect`` (default: the one measured) and the residual sd the one measured on the
    ``fitted_runs`` the term came from. A plug-in estimate for planning repetitions: an effect
    measured near zero gives a number as uncertain as that effect.

    In a balanced two-level design the coded coefficient is effect / 2 with standard error
    sigma / sqrt(runs), so the t statistic is noncentral t with that ratio as noncentrality
    and runs minus the model's parameters as degrees of freedom (F = t^2)."""
    from scipy import stats

    size = term.effect if effect is None else effect
    df = runs - (fitted_runs - term.df_resid)
    if not (term.F > 0 and math.isfinite(size) and df >= 1):
        return math.nan
    sigma = math.sqrt(term.sum_sq / term.F)  # the residual mean square's root
    ncp = size / 2.0 / sigma * math.sqrt(runs)
    crit = float(stats.t.ppf(1.0 - alpha / 2.0, df))
    up, down = float(stats.nct.sf(crit, df, ncp)), float(stats.nct.cdf(-crit, df, ncp))
    return up if sign > 0 else down if sign < 0 else up + down


def reps_for(
    parts: Sequence[tuple[Term, int]],
    *,
    fitted_runs: int,
    cells: int,
    goal: float = 0.8,
    most: int = 10**6,
) -> int | None:
    """The fewest repetitions per cell at which every part's test holds with its sign (the
    product of their :func:`power`, as if independent) with probability ``goal``; None when an
    effect was measured the other way (or is zero), or even ``most`` repetitions fall short."""
    if any(not sign * t.effect > 0 for t, sign in parts):
        return None

    def reached(reps: int) -> bool:
        runs = reps * cells
        return (
            math.prod(power(t, fitted_runs=fitted_runs, runs=runs, sign=s) for t, s in parts)
            >= goal
        )

    if not reached(most):
        return None
    lo, hi = 1, most  # power grows with the repetitions when every effect has its sign
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if not reached(mid) else (lo, mid)
    return max(hi, 2)
