"""The paper's claims, each tested on measured data and reported as holding or not.

Tuning claims are read off the ANOVA table (p < alpha and the sign of the effect the paper
reports). Comparison claims use one-sided paired t-tests (``scipy.stats.ttest_rel``), pairing
trials by their seed (and operator, when paradigms are compared over both operators), with the
Holm correction over every test of the comparison family; the Wilcoxon signed-rank p is given
alongside for readers who prefer it (with 5 pairs its smallest possible one-sided p is 1/32, so it
cannot survive a correction over a family this size, which is why the t-test is the primary test).

A claim that does not hold is "not testable with n = ..." rather than refuted when its tests had
too few pairs to reach significance at all: the smallest p a test of n paired differences can
give without leaning on their normality is the exact sign-flip test's, every difference the
same way, 2^-n one-sided (:func:`smallest_p`), Holm-corrected over the family like the real p
(Holm's adjusted p only grows with each raw p, so every test at its floor is each test's best
case). A t-test can go below that floor only by trusting the normal model, so a claim that
holds by the t-test still holds; one that fails where even the floor would fail says nothing.
An ANOVA term is testable while the model has residual degrees of freedom.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd

from app.control.paradigms import SLUGS
from app.experiments.anova import Term, cell_means

Finding = dict[str, Any]
T, L, H, P = "execution_time_s", "trajectory_length_m", "assistance_mean_n", "precision_m"
ERR = "placement_error_mean_mm"


def _holm(ps: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values; statsmodels is imported here, not by every server start."""
    from statsmodels.stats.multitest import multipletests

    return [float(p) for p in multipletests(list(ps), method="holm")[1]]


def _clean(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def smallest_p(n: int, *, sides: int = 1) -> float:
    """The smallest p of ``n`` paired differences under the exact sign-flip test (all of them
    the same way): what no distribution-free test can beat; 1 with fewer than two pairs."""
    return 1.0 if n < 2 else min(1.0, sides * 0.5**n)


def too_few(n: int, alpha: float, *, sides: int = 1) -> bool:
    """Whether ``n`` pairs are too few for any distribution-free test to reach ``alpha``."""
    return not smallest_p(n, sides=sides) < alpha


def _limited(finding: Finding, rule: str) -> None:
    """Mark a claim that does not hold because its tests could not: ``too_few`` names the
    smallest n of the tests that could not reach significance (rule "all": every failed test
    is one; "any": one of them is, as it might have been the one to hold)."""
    if finding["holds"]:
        return
    failed = [e for e in finding["evidence"] if not e["holds"]]
    blind = [e for e in failed if e.get("testable") is False]
    if blind and (rule == "any" or len(blind) == len(failed)):
        finding["too_few"] = {"n": min(int(e.get("n", 0)) for e in blind)}


# --- tuning ------------------------------------------------------------------------------------


def _term(terms: Sequence[Term], metric: str, term: str) -> Term | None:
    """The term of ``metric``; an interaction matches in either factor order."""
    want = set(term.split(":"))
    for t in terms:
        if t.metric == metric and set(t.term.split(":")) == want:
            return t
    return None


def _signed(
    terms: Sequence[Term], metric: str, term: str, sign: int, alpha: float
) -> dict[str, Any]:
    t = _term(terms, metric, term)
    ok = t is not None and t.p < alpha and t.effect * sign > 0
    return {
        "metric": metric,
        "term": term,
        "expected": "positive" if sign > 0 else "negative",
        "effect": None if t is None else _clean(t.effect),
        "F": None if t is None else _clean(t.F),
        "p": None if t is None else _clean(t.p),
        "holds": bool(ok),
        **_anova_testable(t),
    }


def _anova_testable(t: Term | None) -> dict[str, Any]:
    """An F test can give any p while the model has residual degrees of freedom."""
    return {"testable": bool(t is not None and math.isfinite(t.p) and t.df_resid >= 1)}


def tuning(terms: Sequence[Term], frame: pd.DataFrame, *, alpha: float = 0.05) -> list[Finding]:
    """The claims of the paper's "Parameter Tuning for Haptic Rendering" section.

    ``frame`` holds one row per run with the factor columns (f_max, k_max, xi_s, xi_c, ...) at
    their numeric levels and the metric columns.
    """
    out: list[Finding] = []

    def claim(text: str, parts: list[dict[str, Any]], **extra: Any) -> None:
        for p in parts:
            p.setdefault("n", len(frame))  # the runs the ANOVA had
        out.append({"claim": text, "holds": all(p["holds"] for p in parts), "evidence": parts})
        out[-1].update(extra)
        _limited(out[-1], "all")

    claim(
        "f_MAX high cuts completion time T and trajectory length L and raises assistance H",
        [
            _signed(terms, T, "f_max", -1, alpha),
            _signed(terms, L, "f_max", -1, alpha),
            _signed(terms, H, "f_max", +1, alpha),
        ],
    )
    claim(
        "xi_A and xi_S low cut completion time T and trajectory length L",
        [_signed(terms, m, f, +1, alpha) for f in ("xi_a", "xi_s") for m in (T, L)],
    )

    # interactions on H, judged by the F test and the four cell means
    def levels(f: str) -> tuple[object, object]:
        lo, hi = sorted(frame[f].unique())
        return lo, hi

    def interaction(a: str, b: str, text: str, shape: Any) -> None:
        t = _term(terms, H, f"{a}:{b}")
        means = cell_means(frame, metric=H, a=a, b=b)
        (lo_a, hi_a), (lo_b, hi_b) = levels(a), levels(b)
        ok = shape(lambda la, lb: means[f"{a}={la},{b}={lb}"], lo_a, hi_a, lo_b, hi_b)
        part = {
            "metric": H,
            "term": f"{a}:{b}",
            "effect": None if t is None else _clean(t.effect),
            "F": None if t is None else _clean(t.F),
            "p": None if t is None else _clean(t.p),
            "cell_means": means,
            "holds": bool(t is not None and t.p < alpha and ok),
            **_anova_testable(t),
        }
        claim(text, [part])

    # the simple effect of k_MAX at xi_S high: k_MAX low gives more assistance
    interaction(
        "k_max",
        "xi_s",
        "with xi_S high, k_MAX low raises assistance H (k_max x xi_s interaction)",
        lambda m, lo_a, hi_a, lo_b, hi_b: m(lo_a, hi_b) > m(hi_a, hi_b),
    )
    # the most assistance of the four cells at xi_C high, xi_S low
    interaction(
        "xi_c",
        "xi_s",
        "xi_C x xi_S interact on assistance H, with the most H at xi_C high and xi_S low",
        lambda m, lo_a, hi_a, lo_b, hi_b: all(
            m(hi_a, lo_b) >= m(x, y) for x in (lo_a, hi_a) for y in (lo_b, hi_b)
        ),
    )

    # "not significantly affected": no main effect on P survives Holm over the six of them
    mains = [t for t in terms if t.metric == P and ":" not in t.term]
    inter = [t for t in terms if t.metric == P and ":" in t.term]
    ps = [t.p if math.isfinite(t.p) else 1.0 for t in mains]
    holm = _holm(ps) if ps else []
    parts = [
        {
            "metric": P,
            "term": t.term,
            "effect": _clean(t.effect),
            "F": _clean(t.F),
            "p": _clean(t.p),
            "p_holm": _clean(float(q)),
            # an absence holds only where a presence could have been seen
            "holds": bool(not q < alpha) and _anova_testable(t)["testable"],
            **_anova_testable(t),
        }
        for t, q in zip(mains, holm, strict=True)
    ]
    claim(
        "precision P is not significantly affected by the factors "
        "(no main effect significant after Holm)",
        parts or [{"metric": P, "term": None, "holds": False, "testable": False}],
        smallest_interaction_p=_clean(min((t.p for t in inter), default=math.nan)),
    )
    return out


# the paper's effects on the assistance H (Parameter Tuning for Haptic Rendering), in N
PAPER_H_EFFECTS: dict[str, float] = {
    "f_MAX high": 2.483,
    "k_MAX low with xi_S high": 9.237,
}


# the paradigms that render a guidance force, whose H a study reports
GUIDED: tuple[str, ...] = ("assist-as-needed", "fixed-assistance")
# the quantiles of H per run that the reports give
QUANTILES: tuple[float, ...] = (0.05, 0.25, 0.5, 0.75, 0.95)


def quantile_key(q: float) -> str:
    """``q05_n`` for the 5 % quantile: the key of a quantile of H in the reports."""
    return f"q{round(100 * q):02d}_n"


def assistance_drawn(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """Per operator and guided paradigm, the distribution of H (the mean guidance force of a
    run) over its runs: mean, sd, quantiles, min and max. An operator who draws a fraction of
    a newton cannot show the paper's effects of several, whatever the factors do, so the
    claims on H are read beside it."""
    out: list[dict[str, Any]] = []
    if H not in frame.columns:
        return out
    for (op, paradigm), rows in frame.groupby(["operator", "paradigm"], sort=True):
        v = pd.to_numeric(rows[H], errors="coerce").dropna()
        if paradigm not in GUIDED or not len(v):
            continue
        row: dict[str, Any] = {"operator": str(op), "paradigm": str(paradigm), "runs": len(v)}
        row["mean_n"] = _clean(float(v.mean()))
        row["sd_n"] = _clean(float(v.std(ddof=1))) if len(v) > 1 else None
        row["min_n"] = _clean(float(v.min()))
        row.update({quantile_key(q): _clean(float(v.quantile(q))) for q in QUANTILES})
        row["max_n"] = _clean(float(v.max()))
        out.append(row)
    return out


# --- comparison --------------------------------------------------------------------------------


@dataclass
class PairedTest:
    metric: str
    a: dict[str, str]
    b: dict[str, str]
    alternative: Literal["less", "greater"]  # mean(a - b) < 0 or > 0
    pair_on: tuple[str, ...]
    n: int = 0
    mean_diff: float = math.nan
    p: float = math.nan
    p_wilcoxon: float = math.nan
    p_holm: float = math.nan
    p_floor: float = math.nan  # the smallest p its n allows, corrected as ``p_holm`` is
    extra: dict[str, Any] = field(default_factory=dict)

    def run(self, frame: pd.DataFrame) -> None:
        from scipy import stats  # seconds to import: only a study that tests pays for it

        def side(sel: dict[str, str]) -> pd.Series:
            rows = frame
            for k, v in sel.items():
                rows = rows[rows[k] == v]
            s = rows.set_index(list(self.pair_on))[self.metric]
            return pd.to_numeric(s, errors="coerce")

        joined = pd.concat([side(self.a), side(self.b)], axis=1, keys=["a", "b"]).dropna()
        self.n = len(joined)
        if self.n < 2:
            return
        d = (joined["a"] - joined["b"]).to_numpy(dtype=float)
        self.mean_diff = float(d.mean())
        if np.allclose(d, d[0]):
            # no variance in the differences: the t statistic is undefined
            self.p = 0.0 if (d[0] < 0) == (self.alternative == "less") and d[0] != 0 else 1.0
        else:
            self.p = float(
                stats.ttest_rel(joined["a"], joined["b"], alternative=self.alternative).pvalue
            )
        if np.any(d != 0):
            w = stats.wilcoxon(joined["a"], joined["b"], alternative=self.alternative)
            self.p_wilcoxon = float(w.pvalue)

    def to_dict(self, alpha: float) -> dict[str, Any]:
        return {
            "metric": self.metric,
            "a": self.a,
            "b": self.b,
            "alternative": f"mean(a - b) {'<' if self.alternative == 'less' else '>'} 0",
            "test": "paired t (one-sided), Holm-corrected",
            "pair_on": list(self.pair_on),
            "n": self.n,
            "mean_diff": _clean(self.mean_diff),
            "p": _clean(self.p),
            "p_holm": _clean(self.p_holm),
            "p_wilcoxon": _clean(self.p_wilcoxon),
            "smallest_p": _clean(self.p_floor),
            "testable": bool(self.p_floor < alpha),
            "holds": bool(self.p_holm < alpha),
        }


def comparison(
    frame: pd.DataFrame, *, alpha: float = 0.05, design_only: bool = False
) -> list[Finding]:
    """The paper's qualitative comparison claims, with paired tests and the Holm correction.

    ``frame``: one row per trial with paradigm, operator, seed and the metric columns.
    ``design_only``: leave out of the family every test that names a paradigm or operator the
    frame does not hold (a design of naive participants only has no expert to compare), so
    that untestable tests do not tighten the correction of the others; a claim left with no
    test is reported with ``testable`` False. ``sgm study power`` uses it.
    """
    both = ("operator", "seed")
    present = [p for p in SLUGS if p in set(frame["paradigm"])]
    ma, ft = "mostly-autonomous", "full-teleoperation"

    def vs(metric: str, a: str, b: str, alt: Literal["less", "greater"]) -> PairedTest:
        return PairedTest(metric, {"paradigm": a}, {"paradigm": b}, alt, both)

    def ops(
        metric: str, paradigm: str, a: str, b: str, alt: Literal["less", "greater"]
    ) -> PairedTest:
        return PairedTest(
            metric,
            {"paradigm": paradigm, "operator": a},
            {"paradigm": paradigm, "operator": b},
            alt,
            ("seed",),
        )

    claims: list[tuple[str, str, list[PairedTest]]] = [
        (
            "mostly-autonomous is the fastest paradigm",
            "all",
            [vs(T, ma, p, "less") for p in present if p != ma],
        ),
        (
            "mostly-autonomous is the most accurate paradigm (placement error)",
            "all",
            [vs(ERR, ma, p, "less") for p in present if p != ma],
        ),
        (
            "asme beats msae on execution time and placement error",
            "all",
            [vs(T, "asme", "msae", "less"), vs(ERR, "asme", "msae", "less")],
        ),
        (
            "every autonomous paradigm (msae, asme, mostly-autonomous) beats full-teleoperation"
            " on time",
            "all",
            [vs(T, p, ft, "less") for p in ("msae", "asme", ma)],
        ),
        (
            "under full-teleoperation the naive operator is slower or less precise than the expert",
            "any",
            [ops(T, ft, "naive", "expert", "greater"), ops(ERR, ft, "naive", "expert", "greater")],
        ),
        (
            "under assist-as-needed the expert receives less assistance than the naive operator",
            "all",
            [ops(H, "assist-as-needed", "expert", "naive", "less")],
        ),
        (
            "fixed-assistance renders more assistance than assist-as-needed",
            "all",
            [vs(H, "fixed-assistance", "assist-as-needed", "greater")],
        ),
    ]
    if design_only:
        held = {"paradigm": set(frame["paradigm"]), "operator": set(frame["operator"])}

        def in_design(t: PairedTest) -> bool:
            return all(v in held[k] for sel in (t.a, t.b) for k, v in sel.items())

        claims = [(text, rule, [t for t in ts if in_design(t)]) for text, rule, ts in claims]
    tests = [t for _, _, ts in claims for t in ts]
    for t in tests:
        t.run(frame)
    ps = [t.p if math.isfinite(t.p) else 1.0 for t in tests]
    if ps:
        adjusted = _holm(ps)
        floors = _holm([smallest_p(t.n) for t in tests])
        for t, q, f in zip(tests, adjusted, floors, strict=True):
            t.p_holm, t.p_floor = float(q), float(f)
    out: list[Finding] = []
    for text, rule, ts in claims:
        ev = [t.to_dict(alpha) for t in ts]
        ok = [e["holds"] for e in ev]
        holds = bool(ev) and (all(ok) if rule == "all" else any(ok))
        out.append({"claim": text, "holds": holds, "rule": rule, "evidence": ev})
        if design_only:
            out[-1]["testable"] = bool(ev)
        if ev:
            _limited(out[-1], rule)
    return out


def verdict(finding: Mapping[str, Any]) -> str:
    """A claim's outcome in words: a claim whose tests the study cannot make (it lacks the
    paradigm or operator they compare), or could not make significant with its n, is neither
    held nor refuted."""
    if finding.get("testable") is False:
        return "not testable here"
    if finding["holds"]:
        return "holds"
    if finding.get("too_few"):
        return f"not testable with n = {finding['too_few']['n']}"
    return "does not hold"
