"""Findings are measured: the same code says "holds" on data built to agree with a claim, and
"does not hold" on data built to contradict it."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from app.control.paradigms import SLUGS
from app.experiments import reports, sweep
from app.experiments.anova import table
from app.experiments.findings import (
    assistance_drawn,
    comparison,
    smallest_p,
    too_few,
    tuning,
    verdict,
)
from app.experiments.numbers import num

FACTORS = ["f_max", "k_max", "delta", "xi_s", "xi_c", "xi_a"]
LEVELS = {
    "f_max": (3.0, 7.0),
    "k_max": (50.0, 100.0),
    "delta": (10.0, 20.0),
    "xi_s": (1.0, 3.0),
    "xi_c": (1.0, 3.0),
    "xi_a": (1.0, 3.0),
}


def tuning_frame(agree: bool, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    s = 1.0 if agree else -1.0
    rows = []
    for combo in itertools.product((-1, 1), repeat=6):
        c = dict(zip(FACTORS, combo, strict=True))
        for _ in range(3):
            t = 100 - s * 9 * c["f_max"] + s * 10 * c["xi_a"] + s * 10 * c["xi_s"]
            length = 2.5 - s * 0.1 * c["f_max"] + s * 0.12 * c["xi_a"] + s * 0.2 * c["xi_s"]
            # most H at xi_c high, xi_s low (xi_c x xi_s); k_max low helps at xi_s high
            h = 1.0 + s * 0.5 * c["f_max"] + 0.4 * (c["xi_c"] - c["xi_s"]) / 2
            h += -s * 0.3 * c["xi_c"] * c["xi_s"] - s * 0.3 * c["k_max"] * c["xi_s"]
            p = 0.01 + (0.0 if agree else 0.004 * c["delta"])
            rows.append(
                {f: LEVELS[f][(c[f] + 1) // 2] for f in FACTORS}
                | {
                    "execution_time_s": t + rng.normal(0, 2),
                    "trajectory_length_m": length + rng.normal(0, 0.02),
                    "assistance_mean_n": h + rng.normal(0, 0.05),
                    "precision_m": p + rng.normal(0, 0.001),
                }
            )
    return pd.DataFrame(rows)


def _tune(frame: pd.DataFrame) -> list[dict[str, object]]:
    metrics = ["execution_time_s", "trajectory_length_m", "assistance_mean_n", "precision_m"]
    lows = {f: LEVELS[f][0] for f in FACTORS}
    return tuning(table(frame, metrics=metrics, factors=FACTORS, lows=lows), frame)


def test_tuning_claims_hold_on_agreeing_data() -> None:
    # precision is pure noise here; at seed 0 one of its six tests is a chance false positive
    found = _tune(tuning_frame(agree=True, seed=1))
    assert len(found) == 5
    assert [f["holds"] for f in found] == [True] * 5, [f["claim"] for f in found if not f["holds"]]
    assert all(e["p"] is not None for f in found for e in f["evidence"])


def test_tuning_claims_fail_on_contradicting_data() -> None:
    found = _tune(tuning_frame(agree=False))
    assert [f["holds"] for f in found] == [False] * 5


def comparison_frame(agree: bool) -> pd.DataFrame:
    rng = np.random.default_rng(2)
    base_t = dict(zip(SLUGS, (90, 85, 80, 60, 40, 20), strict=True))
    base_e = dict(zip(SLUGS, (10, 9, 9, 8, 4, 2), strict=True))
    if not agree:
        base_t = {p: 50 for p in SLUGS}
        base_e = {p: 5 for p in SLUGS}
    rows = []
    for p in SLUGS:
        for op in ("expert", "naive"):
            for seed in range(5):
                slow = 30 if (op == "naive" and agree) else 0
                h = {"assist-as-needed": 0.2 if op == "expert" else 0.6, "fixed-assistance": 1.0}
                rows.append(
                    {
                        "paradigm": p,
                        "operator": op,
                        "seed": seed,
                        "execution_time_s": base_t[p] + slow + rng.normal(0, 2),
                        "placement_error_mean_mm": base_e[p] + rng.normal(0, 0.3),
                        "assistance_mean_n": (h.get(p, 0.0) if agree else 0.3)
                        + rng.normal(0, 0.02),
                    }
                )
    return pd.DataFrame(rows)


def test_comparison_claims_follow_the_data() -> None:
    yes = comparison(comparison_frame(agree=True))
    no = comparison(comparison_frame(agree=False))
    assert len(yes) == len(no) == 7
    assert all(f["holds"] for f in yes), [f["claim"] for f in yes if not f["holds"]]
    assert not any(f["holds"] for f in no)
    ev = yes[0]["evidence"][0]
    assert ev["n"] == 10 and ev["p_holm"] >= ev["p"] and "paired t" in ev["test"]


def test_a_claim_the_study_cannot_test_is_neither_held_nor_refuted() -> None:
    """``sgm study compare --operators naive,fitted.json`` has no expert: the two expert-versus-
    naive claims are untestable there, and the others are judged on a family without them."""
    frame = comparison_frame(agree=True)
    frame = frame[frame["operator"] == "naive"]
    found = comparison(frame, design_only=True)
    words = {f["claim"]: verdict(f) for f in found}
    untestable = [c for c, w in words.items() if w == "not testable here"]
    assert len(untestable) == 2 and all("expert" in c for c in untestable)
    assert all(w == "holds" for c, w in words.items() if c not in untestable)
    full = comparison(comparison_frame(agree=True), design_only=True)
    assert [verdict(f) for f in full] == ["holds"] * 7  # nothing missing: the same verdicts


def test_the_smallest_p_of_n_pairs_is_the_sign_flip_tests() -> None:
    assert smallest_p(1) == 1.0 and smallest_p(2) == 0.25 and smallest_p(5) == 1 / 32
    assert smallest_p(5, sides=2) == 1 / 16
    assert too_few(4, 0.05) and not too_few(5, 0.05)  # 1/16 = 0.0625, 1/32 = 0.031


def test_a_claim_with_too_few_pairs_is_not_testable_rather_than_refuted() -> None:
    """One seed: two pairs (expert, naive) per paradigm test, one per operator test. Even
    paradigms 20-70 s apart cannot be shown with that, so no claim "does not hold"."""
    frame = comparison_frame(agree=True)
    words = [verdict(f) for f in comparison(frame[frame["seed"] == 0])]
    assert "does not hold" not in words
    assert {w for w in words if w != "holds"} <= {
        "not testable with n = 1",
        "not testable with n = 2",
    }
    assert "not testable with n = 2" in words
    # ten pairs and no difference at all: refuted, as before
    no = comparison(comparison_frame(agree=False))
    assert verdict(no[0]) == "does not hold" and no[0]["evidence"][0]["testable"]
    # five pairs of an operator test in a family of 19 cannot pass Holm even at the floor
    ops = next(f for f in no if f["claim"].startswith("under full-teleoperation"))
    assert verdict(ops) == "not testable with n = 5"
    assert all(not e["testable"] and e["smallest_p"] >= 0.05 for e in ops["evidence"])


def _sweep_frame(seeds: int, gain: float) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    rows = []
    for p, lv, op, seed in itertools.product(
        ("full-teleoperation", "asme"), (0.0, 200.0), ("expert", "naive"), range(seeds)
    ):
        t = 80.0 - (gain if p == "asme" else 0.0) + lv / 20 + rng.normal(0, 2)
        rows.append(
            {"paradigm": p, "delay": lv, "operator": op, "seed": seed, "rep": seed,
             "completed": True, "execution_time_s": t}
        )  # fmt: skip
    return pd.DataFrame(rows)


def test_a_sweep_with_one_seed_says_it_cannot_tell() -> None:
    """``sgm study delay --reps 1``: two pairs per level (expert and naive)."""
    kw = {"factor": "delay", "metrics": ["execution_time_s"], "baseline": "full-teleoperation"}
    few = sweep.analyse(_sweep_frame(1, gain=0.0), alpha=0.05, **kw)
    (row,) = few["advantage"]
    assert row["outcome"] == "untestable"
    assert sweep.verdict(row, few["levels"], " ms") == "not testable with n = 2 at 0 ms"
    assert "not testable with n = 2" in "\n".join(sweep.markdown(few, labels={}, unit="ms"))
    many = sweep.analyse(_sweep_frame(5, gain=0.0), alpha=0.05, **kw)
    assert sweep.verdict(many["advantage"][0], many["levels"], " ms") == "no advantage at 0 ms"
    kept = sweep.analyse(_sweep_frame(5, gain=30.0), alpha=0.05, **kw)
    assert sweep.verdict(kept["advantage"][0], kept["levels"], " ms") == "keeps it up to 200 ms"


def test_the_least_degraded_paradigm_is_named_by_test_not_by_its_mean() -> None:
    kw = {"factor": "delay", "metrics": ["execution_time_s"], "baseline": "full-teleoperation"}
    same = _sweep_frame(5, gain=0.0)  # both paradigms slow down alike: only noise differs
    slower = same["delay"] > 0
    less = same.assign(
        execution_time_s=same["execution_time_s"] - 8.0 * (slower & (same["paradigm"] == "asme"))
    )
    picked = sweep.analyse(less, alpha=0.05, **kw)["least_degraded"]["all"]["execution_time_s"]
    assert picked["paradigm"] == "asme" and picked["significant"]
    assert sweep.least_verdict(picked).startswith("asme (its change smaller than every other")
    tied = sweep.analyse(same, alpha=0.05, **kw)["least_degraded"]["all"]["execution_time_s"]
    assert not tied["significant"] and tied["testable"]
    assert sweep.least_verdict(tied).startswith(
        f"none by test: {tied['paradigm']} has the smallest mean change"
    )
    few = sweep.analyse(_sweep_frame(1, gain=0.0), alpha=0.05, **kw)
    text = "\n".join(sweep.markdown(few, labels={}, unit="ms"))
    assert "has the smallest mean change; not testable with n = 2" in text


def test_the_tuning_report_names_the_assistance_drawn() -> None:
    frame = tuning_frame(agree=True).assign(operator="naive", paradigm="assist-as-needed")
    (drawn,) = assistance_drawn(frame)
    h = frame["assistance_mean_n"]
    assert (drawn["operator"], drawn["paradigm"], drawn["runs"]) == (
        "naive", "assist-as-needed", len(frame)
    )  # fmt: skip
    assert drawn["mean_n"] == pytest.approx(h.mean())
    assert drawn["sd_n"] == pytest.approx(h.std(ddof=1))
    text = "\n".join(reports.assistance_markdown([drawn]))
    assert "2.5 N (f_MAX high)" in text and "9.2 N (k_MAX low with xi_S high)" in text
    assert f"| naive | assist-as-needed | {len(frame)} | {num(h.mean())} |" in text


def test_the_assistance_distribution_is_per_operator_and_guided_paradigm() -> None:
    """Known values: the quantiles are the runs' (linear interpolation), and a paradigm that
    renders no guidance force is left out."""
    h = {"assist-as-needed": [0.0, 1.0, 2.0, 3.0, 4.0], "fixed-assistance": [10.0, 20.0]}
    frame = pd.DataFrame(
        [
            {"operator": op, "paradigm": p, "assistance_mean_n": v + (op == "naive")}
            for op in ("naive", "expert")
            for p, vs in [*h.items(), ("msae", [0.0, 0.0])]
            for v in vs
        ]
    )
    rows = {(d["operator"], d["paradigm"]): d for d in assistance_drawn(frame)}
    assert sorted(rows) == [
        ("expert", "assist-as-needed"), ("expert", "fixed-assistance"),
        ("naive", "assist-as-needed"), ("naive", "fixed-assistance"),
    ]  # fmt: skip
    aan = rows["naive", "assist-as-needed"]
    assert (aan["runs"], aan["mean_n"], aan["min_n"], aan["max_n"]) == (5, 3.0, 1.0, 5.0)
    assert aan["sd_n"] == pytest.approx(np.std([0, 1, 2, 3, 4], ddof=1))
    assert [aan[k] for k in ("q05_n", "q25_n", "q50_n", "q75_n", "q95_n")] == pytest.approx(
        [1.2, 2.0, 3.0, 4.0, 4.8]
    )
    assert rows["expert", "fixed-assistance"]["q50_n"] == 15.0
    text = "\n".join(reports.assistance_markdown(list(rows.values()), tuning=False))
    assert "only as a chart" in text and "2.5 N (f_MAX high)" in text
    assert "| naive | assist-as-needed | 5 | 3.00 | 1.58 | 1.00 | 1.20 | 2.00 | 3.00 |" in text


def test_numbers_are_shown_at_significant_digits() -> None:
    assert [num(v) for v in (0.00123456, 0.0451, 38.19000000000097, 1234.5, -3.9)] == [
        "0.00123", "0.0451", "38.2", "1234", "-3.90"
    ]  # fmt: skip
    assert num(None) == "–" and num(float("nan")) == "–" and num(0.0) == "0" and num(7) == "7"
    assert num(3.2e-6) == "3.20e-06"
