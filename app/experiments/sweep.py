"""A sweep study: the paradigms along one numeric factor (the network delay, for instance).

A two-level ANOVA says whether a factor matters; a sweep says how each paradigm's metrics move
as the factor grows, and where a paradigm stops being better than a baseline (full
teleoperation). With paired seeding, repetition r meets the same world and operator noise in
every cell, so each paradigm is compared with the baseline at the same level by a one-sided
paired t-test over (operator, seed). The tests are per level and uncorrected: they locate where
an advantage ends, they are not a family of claims.

A test with too few pairs for any distribution-free test to reach significance (n pairs give
at best p = 2^-n one-sided: :func:`app.experiments.findings.smallest_p`) is reported "not testable
with n = ...", never as an advantage lost or never had.

Incomplete runs (the time limit reached before both items were placed) are listed, never
dropped: their execution time is the limit, a lower bound on what they would have taken.

A sweep may carry one with/without factor (levels false and true: ``port.passivity``, the device
port's passivity controller). The tables above are then made for each of its levels, and a
contrast table gives, per paradigm, level and metric, the mean with it minus the mean without
it, by a two-sided paired t-test over (operator, seed), and whether the paired runs were
identical (as they must be where the factor can change nothing: no guidance force to render).
"""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from app.experiments.findings import PairedTest, too_few
from app.experiments.numbers import num, p_value
from app.lab.plots import _operators, _paradigms, colors
from app.lab.plots import figure as new_figure

T, ERR = "execution_time_s", "placement_error_mean_mm"
LOWER_IS_BETTER = ("execution_time_s", "placement_error_mean_mm", "trajectory_length_m")


def _f(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _mean(frame: pd.DataFrame, metric: str) -> float:
    v = pd.to_numeric(frame[metric], errors="coerce").dropna()
    return float(v.mean()) if len(v) else math.nan


def analyse(
    frame: pd.DataFrame,
    *,
    factor: str,
    metrics: Sequence[str],
    baseline: str,
    alpha: float,
    condition: str | None = None,
) -> dict[str, Any]:
    """The sweep's tables: per-level means, degradation, advantage over ``baseline``, failures.

    ``frame``: one row per run with paradigm, operator, seed, completed, the metrics and a
    column named ``factor`` (and one named ``condition``, the with/without factor, if given):
    then every table is made at each of its levels (rows tagged with it) and ``contrast``
    compares the two.
    """
    if condition is None:
        return _tables(frame, factor=factor, metrics=metrics, baseline=baseline, alpha=alpha)
    parts = {
        c: _tables(
            frame[frame[condition] == c],
            factor=factor,
            metrics=metrics,
            baseline=baseline,
            alpha=alpha,
        )
        for c in (False, True)
    }
    out: dict[str, Any] = {**parts[False], "condition": condition}
    for key in ("means", "degradation", "advantage", "incomplete"):
        out[key] = [{**row, condition: c} for c, part in parts.items() for row in part[key]]
    out["least_degraded"] = {
        f"{op}, {condition} = {str(c).lower()}": by_metric
        for c, part in parts.items()
        for op, by_metric in part["least_degraded"].items()
    }
    out["contrast"] = contrast(
        frame, factor=factor, condition=condition, metrics=metrics, alpha=alpha
    )
    return out


def contrast(
    frame: pd.DataFrame,
    *,
    factor: str,
    condition: str,
    metrics: Sequence[str],
    alpha: float = 0.05,
) -> list[dict[str, Any]]:
    """Per metric, paradigm and level: mean with ``condition`` minus mean without it (pairs:
    operator and seed; two-sided paired t-test), whether every pair was identical, and
    whether its n could reach ``alpha`` at all."""
    rows: list[dict[str, Any]] = []
    levels = sorted(frame[factor].unique().tolist())
    for m in metrics:
        for p in _paradigms(frame):
            for lv in levels:
                at = frame[(frame["paradigm"] == p) & (frame[factor] == lv)]
                on, off = at[at[condition] == True], at[at[condition] == False]  # noqa: E712
                key = ["operator", "seed"]
                a = pd.to_numeric(on.set_index(key)[m], errors="coerce")
                b = pd.to_numeric(off.set_index(key)[m], errors="coerce")
                both = pd.concat([a, b], axis=1, keys=["a", "b"]).dropna()
                d = (both["a"] - both["b"]).to_numpy(dtype=float)
                same = bool((d == 0.0).all()) if len(d) else None
                p_value = math.nan
                if len(d) >= 2:
                    if np.allclose(d, d[0]):  # no spread: the t statistic is undefined
                        p_value = 0.0 if d[0] != 0.0 else 1.0
                    else:
                        from scipy import stats  # imported by a study that tests, not at start

                        p_value = float(stats.ttest_rel(both["a"], both["b"]).pvalue)
                rows.append(
                    {
                        "metric": m,
                        "paradigm": p,
                        factor: lv,
                        "without": _f(_mean(off, m)),
                        "with": _f(_mean(on, m)),
                        "diff": _f(float(d.mean())) if len(d) else None,
                        "n": len(d),
                        "p": _f(p_value),
                        "testable": not too_few(len(d), alpha, sides=2),
                        "identical": same,
                    }
                )
    return rows


def _tables(
    frame: pd.DataFrame,
    *,
    factor: str,
    metrics: Sequence[str],
    baseline: str,
    alpha: float,
) -> dict[str, Any]:
    """:func:`analyse` without a with/without factor."""
    levels = sorted(frame[factor].unique().tolist())
    lo, hi = levels[0], levels[-1]
    paradigms = _paradigms(frame)
    compared = [m for m in metrics if m in LOWER_IS_BETTER]

    means: list[dict[str, Any]] = []
    for p in paradigms:
        for op in [*_operators(frame), "all"]:
            for lv in levels:
                sel = frame[(frame["paradigm"] == p) & (frame[factor] == lv)]
                if op != "all":
                    sel = sel[sel["operator"] == op]
                if sel.empty:
                    continue
                row: dict[str, Any] = {"paradigm": p, "operator": op, factor: lv, "n": len(sel)}
                row["completed"] = int(sel["completed"].sum())
                row.update({m: _f(_mean(sel, m)) for m in metrics})
                means.append(row)

    degradation: list[dict[str, Any]] = []
    groups = [*_operators(frame), "all"] if len(_operators(frame)) > 1 else ["all"]
    for m, op, p in itertools.product(compared, groups, paradigms):
        sub = frame if op == "all" else frame[frame["operator"] == op]
        at = sub[sub["paradigm"] == p]
        a0, a1 = _mean(at[at[factor] == lo], m), _mean(at[at[factor] == hi], m)
        test = PairedTest(
            m, {"paradigm": p, factor: hi}, {"paradigm": p, factor: lo}, "greater",
            ("operator", "seed"),
        )  # fmt: skip
        test.run(sub)
        degradation.append(
            {
                "metric": m,
                "operator": op,
                "paradigm": p,
                "at_low": _f(a0),
                "at_high": _f(a1),
                "change": _f(a1 - a0),
                "change_pct": _f(100.0 * (a1 - a0) / a0) if a0 else None,
                "n": test.n,
                "p": _f(test.p),
                "significant": bool(test.p < alpha),
                "testable": not too_few(test.n, alpha),
            }
        )

    advantage: list[dict[str, Any]] = []
    for m in compared:
        for p in paradigms:
            if p == baseline:
                continue
            per_level = []
            for lv in levels:
                test = PairedTest(
                    m, {"paradigm": p, factor: lv}, {"paradigm": baseline, factor: lv}, "less",
                    ("operator", "seed"),
                )  # fmt: skip
                test.run(frame)
                per_level.append(
                    {
                        "level": lv,
                        "n": test.n,
                        "mean_diff": _f(test.mean_diff),
                        "p": _f(test.p),
                        "better": bool(test.p < alpha),
                        "testable": not too_few(test.n, alpha),
                    }
                )
            better = [e["better"] for e in per_level]
            first = None if all(better) else per_level[better.index(False)]
            if first is None:
                lost, kind = None, "kept"
            elif not first["testable"]:  # the test that ends it could not have passed
                lost, kind = first["level"], "untestable"
            elif first is per_level[0]:
                lost, kind = lo, "none"  # no advantage to lose
            else:
                lost, kind = first["level"], "lost"
            advantage.append(
                {"metric": m, "paradigm": p, "outcome": kind, "lost_at": lost,
                 "levels": per_level}
            )  # fmt: skip

    failed = frame[~frame["completed"].astype(bool)]
    incomplete = [
        {
            "paradigm": r["paradigm"],
            "operator": r["operator"],
            factor: r[factor],
            "rep": int(r["rep"]),
            "seed": int(r["seed"]),
            "execution_time_s": _f(float(r[T])) if T in r else None,
        }
        for r in failed.to_dict("records")
    ]
    least: dict[str, dict[str, dict[str, Any] | None]] = {}  # operator/"all" -> metric -> pick
    for op in groups:
        sub = frame if op == "all" else frame[frame["operator"] == op]
        least[op] = {
            m: least_degraded(sub, degradation, operator=op, metric=m, factor=factor, alpha=alpha)
            for m in compared
        }
    return {
        "factor": factor,
        "levels": levels,
        "baseline": baseline,
        "alpha": alpha,
        "means": means,
        "degradation": degradation,
        "least_degraded": least,
        "advantage": advantage,
        "incomplete": incomplete,
    }


def least_degraded(
    frame: pd.DataFrame,
    degradation: Sequence[Mapping[str, Any]],
    *,
    operator: str,
    metric: str,
    factor: str,
    alpha: float,
) -> dict[str, Any] | None:
    """The paradigm with the smallest mean change from the lowest level to the highest, and
    whether it is the least degraded by test: a one-sided paired t-test (pairs: operator and
    seed) that its change is smaller than each other paradigm's. It is when every one of those
    tests is significant (all must hold, so no correction), so a smallest mean alone is never
    reported as a finding."""
    rows = [
        d
        for d in degradation
        if d["metric"] == metric and d["operator"] == operator and d["change"] is not None
    ]
    if not rows:
        return None
    best = min(rows, key=lambda d: d["change"])["paradigm"]
    levels = sorted(frame[factor].unique().tolist())
    at = frame.set_index(["paradigm", "operator", "seed", factor])[metric]
    at = pd.to_numeric(at, errors="coerce")
    # one row per paradigm, operator and seed: its change from the lowest level to the highest
    change = (at.xs(levels[-1], level=factor) - at.xs(levels[0], level=factor)).dropna()
    changes = change.rename(metric).reset_index()
    versus = []
    for other in sorted({str(d["paradigm"]) for d in rows} - {best}):
        test = PairedTest(
            metric, {"paradigm": best}, {"paradigm": other}, "less", ("operator", "seed")
        )
        test.run(changes)
        versus.append(
            {
                "paradigm": other,
                "n": test.n,
                "mean_diff": _f(test.mean_diff),
                "p": _f(test.p),
                "smaller": bool(test.p < alpha),
                "testable": not too_few(test.n, alpha),
            }
        )
    return {
        "paradigm": best,
        "significant": bool(versus) and all(v["smaller"] for v in versus),
        "testable": all(v["testable"] for v in versus),
        "versus": versus,
    }


def least_verdict(pick: Mapping[str, Any] | None) -> str:
    """A least-degraded pick in words: by test, or only the smallest mean change."""
    if pick is None:
        return "–"
    name = pick["paradigm"]
    if pick["significant"]:
        worst = max(v["p"] for v in pick["versus"])
        return f"{name} (its change smaller than every other paradigm's, p <= {p_value(worst)})"
    if not pick["testable"]:
        n = min(v["n"] for v in pick["versus"])
        return f"{name} has the smallest mean change; not testable with n = {n}"
    lost = [v for v in pick["versus"] if not v["smaller"]]
    against = ", ".join(f"{v['paradigm']} (p {p_value(v['p'])})" for v in lost)
    return (
        f"none by test: {name} has the smallest mean change, not significantly smaller than "
        f"{against}"
    )


def figure(
    frame: pd.DataFrame,
    *,
    factor: str,
    metric: str,
    labels: Mapping[str, str],
    condition: str | None = None,
) -> bytes:
    """``metric`` against ``factor``, one line per paradigm (mean, bars: standard error), one
    panel per operator and one pooled; with ``condition``, a solid line with it and a dashed
    one without it."""
    operators = _operators(frame)
    if len(operators) > 1:
        operators.append("all")
    fig = new_figure(figsize=(4.2 * len(operators), 4.0), dpi=100, layout="constrained")
    axes = fig.subplots(1, len(operators), squeeze=False, sharey=True)[0]
    levels = sorted(frame[factor].unique().tolist())
    variants: list[tuple[bool | None, str, str]] = [(None, "-", "")]
    if condition is not None:
        name = labels.get(condition, condition)
        variants = [(True, "-", f" ({name})"), (False, "--", f" (no {name})")]
    for ax, op in zip(axes, operators, strict=True):
        sel = frame if op == "all" else frame[frame["operator"] == op]
        for p in _paradigms(frame):
            for c, style, suffix in variants:
                at = sel[sel["paradigm"] == p]
                if c is not None and condition is not None:
                    at = at[at[condition] == c]
                ys, es = [], []
                for lv in levels:
                    v = pd.to_numeric(at.loc[at[factor] == lv, metric], errors="coerce").dropna()
                    ys.append(float(v.mean()) if len(v) else math.nan)
                    es.append(float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0)
                ax.errorbar(
                    levels, ys, yerr=es, marker="o", ms=4, capsize=3, label=p + suffix,
                    color=colors().get(p), linestyle=style,
                )  # fmt: skip
        ax.set_title("both operators" if op == "all" else f"{op} operator")
        ax.set_xlabel(labels.get(factor, factor))
        ax.set_xticks(levels)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(labels.get(metric, metric))
    axes[-1].legend(fontsize="small", loc="best")
    fig.suptitle(f"{labels.get(metric, metric)} against {labels.get(factor, factor)}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def verdict(a: Mapping[str, Any], levels: Sequence[Any], unit: str = "") -> str:
    """One advantage row in words."""
    if a["outcome"] == "untestable":
        n = next(e["n"] for e in a["levels"] if e["level"] == a["lost_at"])
        return f"not testable with n = {n} at {a['lost_at']:g}{unit}"
    if a["outcome"] == "none":
        return f"no advantage at {levels[0]:g}{unit}"
    if a["outcome"] == "kept":
        return f"keeps it up to {levels[-1]:g}{unit}"
    return f"loses it at {a['lost_at']:g}{unit}"


def _n(v: Any) -> str:
    return num(v)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{v:.0f}"


def _p(row: Mapping[str, Any]) -> str:
    """A test's p as the tables print it, or why it has none worth reading."""
    if not row.get("testable", True) and not row.get("identical"):
        return f"not testable with n = {row['n']}"
    return p_value(row["p"])


def markdown(sweep: dict[str, Any], *, labels: Mapping[str, str], unit: str) -> list[str]:
    """The report's sweep section (findings tables); with a with/without factor, its contrast
    table first, then the findings at each of its levels."""
    cond = sweep.get("condition")
    if cond is None:
        return _markdown(sweep, labels=labels, unit=unit)
    factor, lv = sweep["factor"], sweep["levels"]
    name = labels.get(cond, cond)
    u = f" {unit}" if unit else ""
    lines = [
        f"## With and without {name}",
        "",
        f"Per paradigm and {labels.get(factor, factor)}: mean with {name}, without it, and the "
        "paired difference (two-sided paired t-test, pairs of operator and seed; 'identical': "
        "every pair gave the very same value).",
        "",
        f"| metric | paradigm | {labels.get(factor, factor)} | without | with | difference "
        "| p | identical |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sweep["contrast"]:
        lines.append(
            f"| {labels.get(r['metric'], r['metric'])} | {r['paradigm']} | {r[factor]:g}{u} | "
            f"{_n(r['without'])} | {_n(r['with'])} | {_n(r['diff'])} | {_p(r)} | "
            f"{ {True: 'yes', False: 'no', None: '–'}[r['identical']] } |"
        )
    lines.append("")
    for c in (False, True):
        sub = {
            "factor": factor,
            "levels": lv,
            "baseline": sweep["baseline"],
            "alpha": sweep["alpha"],
            "degradation": [d for d in sweep["degradation"] if d[cond] is c],
            "advantage": [a for a in sweep["advantage"] if a[cond] is c],
            "incomplete": [r for r in sweep["incomplete"] if r[cond] is c],
            "least_degraded": {
                k.split(", ")[0]: v
                for k, v in sweep["least_degraded"].items()
                if k.endswith(f"= {str(c).lower()}")
            },
        }
        body = _markdown(sub, labels=labels, unit=unit)
        body[0] = f"## Findings along {labels.get(factor, factor)}, {cond} = {str(c).lower()}"
        lines += body
    return lines


def _markdown(sweep: dict[str, Any], *, labels: Mapping[str, str], unit: str) -> list[str]:
    factor, base, lv = sweep["factor"], sweep["baseline"], sweep["levels"]
    u = f" {unit}" if unit else ""
    lines = ["## Findings along " + labels.get(factor, factor), ""]
    lines += [
        f"Degradation: mean at {lv[-1]:g}{u} minus mean at {lv[0]:g}{u}, per operator and "
        "pooled ('all') (p: one-sided paired t-test that it grows, pairs of operator and seed).",
        "",
        "| metric | operator | paradigm | at "
        + f"{lv[0]:g}{u} | at {lv[-1]:g}{u} | change | change % | p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in sweep["degradation"]:
        lines.append(
            f"| {labels.get(d['metric'], d['metric'])} | {d['operator']} | {d['paradigm']} | "
            f"{_n(d['at_low'])} | {_n(d['at_high'])} | {_n(d['change'])} | "
            f"{_pct(d['change_pct'])} | {_p(d)} |"
        )
    lines += [
        "",
        "Least degraded: the paradigm whose change is smaller than every other paradigm's by a "
        "one-sided paired t-test (pairs of operator and seed, each test p < "
        f"{sweep['alpha']}); where a test fails, the paradigm with the smallest mean change is "
        "named as that, not as a finding.",
        "",
    ]
    for op, by_metric in sweep["least_degraded"].items():
        who = "both operators" if op == "all" else f"the {op} operator"
        for m, pick in by_metric.items():
            lines.append(f"- Least degraded on {labels.get(m, m)}, {who}: {least_verdict(pick)}.")
    lines += [
        "",
        f"Advantage over {base}: at each level, a one-sided paired t-test (uncorrected, "
        f"p < {sweep['alpha']}) that the paradigm's mean is lower; the cell gives the mean "
        f"difference (paradigm − {base}) and a ✓ where it is significant. A level whose n "
        "pairs could not reach significance by any distribution-free test (the smallest p of n "
        "pairs is 2^-n) is not testable: its verdict says so.",
        "",
        "| metric | paradigm | " + " | ".join(f"{v:g}{u}" for v in lv) + " | verdict |",
        "|---|---|" + "---|" * len(lv) + "---|",
    ]
    for a in sweep["advantage"]:
        cells = [f"{_n(e['mean_diff'])}{' ✓' if e['better'] else ''}" for e in a["levels"]]
        lines.append(
            f"| {labels.get(a['metric'], a['metric'])} | {a['paradigm']} | "
            + " | ".join(cells)
            + f" | {verdict(a, lv, u)} |"
        )
    lines.append("")
    inc = sweep["incomplete"]
    if inc:
        lines += [f"Runs that did not complete ({len(inc)}):", ""]
        lines += ["| paradigm | operator | " + factor + " | rep | seed |", "|---|---|---|---|---|"]
        for r in inc:
            lines.append(
                f"| {r['paradigm']} | {r['operator']} | {r[factor]:g} | {r['rep']} | {r['seed']} |"
            )
    else:
        lines.append("Every run completed.")
    lines.append("")
    return lines
