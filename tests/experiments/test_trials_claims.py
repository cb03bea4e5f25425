"""Headless trials: every paradigm completes for both operators over seeds 0-9, and the paper's
qualitative results hold in simulation, measured from those runs."""

from __future__ import annotations

import math
import statistics

import pytest

from app.control.paradigms import PRESETS, SLUGS
from app.episode.batch import run_batch
from app.episode.trial import run_trial
from app.operators.human import PROFILES

# 120 whole trials in its fixture, ten at a time: a guard against a hang, not a bound on time
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

SEEDS = range(10)
OPERATORS = ("expert", "naive")


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, str], list[dict[str, object]]]:
    """Each paradigm and operator's ten seeds as one batch: the same trials as ten
    ``run_trial`` calls, to the bit (tests/episode/test_batch.py), at a fraction of the CPU."""
    out: dict[tuple[str, str], list[dict[str, object]]] = {}
    for slug in SLUGS:
        for op in OPERATORS:
            batch = run_batch(PRESETS[slug], operator=PROFILES[op], seeds=list(SEEDS))
            out[slug, op] = [{**m.to_dict(), "seed": s} for s, m in zip(SEEDS, batch, strict=True)]
    return out


def mean(runs: dict, slug: str, op: str, key: str) -> float:  # type: ignore[type-arg]
    return statistics.fmean(float(r[key]) for r in runs[slug, op])


def test_every_paradigm_completes_with_both_operators(runs: dict) -> None:  # type: ignore[type-arg]
    failed = [(k, r["seed"]) for k, rs in runs.items() for r in rs if not r["completed"]]
    assert not failed
    for rs in runs.values():
        for r in rs:
            assert len(r["placement_error_mm"]) == 2  # type: ignore[arg-type]
            assert all(e is not None for e in r["placement_error_mm"])  # type: ignore[union-attr]


@pytest.mark.parametrize("op", OPERATORS)
def test_mostly_autonomous_is_fastest(runs: dict, op: str) -> None:  # type: ignore[type-arg]
    """Strictly faster than every paradigm where the operator steers; against asme, whose
    autonomous steering is as quick for the expert (seeds 0-9: 20.59 s, sd 0.34, against
    20.39 s, sd 1.50), the difference must be within two standard errors. (On the streams
    before CACHE_VERSION 4 asme came out slower for these seeds, by chance.)"""
    times = {s: [float(r["execution_time_s"]) for r in runs[s, op]] for s in SLUGS}
    best = statistics.fmean(times["mostly-autonomous"])
    for slug in ("full-teleoperation", "assist-as-needed", "fixed-assistance", "msae"):
        assert best < statistics.fmean(times[slug]), (slug, best)
    asme = times["asme"]
    se = math.sqrt(
        statistics.variance(asme) / len(asme)
        + statistics.variance(times["mostly-autonomous"]) / len(asme)
    )
    assert best <= statistics.fmean(asme) + 2 * se, (best, statistics.fmean(asme), se)


@pytest.mark.parametrize("op", OPERATORS)
def test_mostly_autonomous_is_the_most_accurate(runs: dict, op: str) -> None:  # type: ignore[type-arg]
    """Strictly better than every paradigm where the operator steers; against asme, whose
    autonomous steering places the cube as well, both sit at the release-scatter floor, so the
    measured difference must be within two standard errors (it is reported, not hidden)."""
    errors = {s: [float(r["placement_error_mean_mm"]) for r in runs[s, op]] for s in SLUGS}
    best = statistics.fmean(errors["mostly-autonomous"])
    for slug in ("full-teleoperation", "assist-as-needed", "fixed-assistance", "msae"):
        assert best < statistics.fmean(errors[slug]), (slug, best)
    asme = errors["asme"]
    se = math.sqrt(
        statistics.variance(asme) / len(asme)
        + statistics.variance(errors["mostly-autonomous"]) / len(asme)
    )
    assert best <= statistics.fmean(asme) + 2 * se, (best, statistics.fmean(asme), se)


@pytest.mark.parametrize("op", OPERATORS)
def test_asme_beats_msae(runs: dict, op: str) -> None:  # type: ignore[type-arg]
    assert mean(runs, "asme", op, "execution_time_s") < mean(runs, "msae", op, "execution_time_s")
    assert mean(runs, "asme", op, "placement_error_mean_mm") < mean(
        runs, "msae", op, "placement_error_mean_mm"
    )


@pytest.mark.parametrize("op", OPERATORS)
@pytest.mark.parametrize("slug", ["msae", "asme", "mostly-autonomous"])
def test_autonomy_beats_full_teleoperation_on_time(runs: dict, op: str, slug: str) -> None:  # type: ignore[type-arg]
    full = mean(runs, "full-teleoperation", op, "execution_time_s")
    assert mean(runs, slug, op, "execution_time_s") < full


def test_naive_is_slower_or_less_precise_under_full_teleoperation(runs: dict) -> None:  # type: ignore[type-arg]
    slower = mean(runs, "full-teleoperation", "naive", "execution_time_s") > mean(
        runs, "full-teleoperation", "expert", "execution_time_s"
    )
    worse = mean(runs, "full-teleoperation", "naive", "placement_error_mean_mm") > mean(
        runs, "full-teleoperation", "expert", "placement_error_mean_mm"
    )
    assert slower or worse


def test_expert_receives_less_assist_as_needed_than_naive(runs: dict) -> None:  # type: ignore[type-arg]
    expert = mean(runs, "assist-as-needed", "expert", "assistance_mean_n")
    naive = mean(runs, "assist-as-needed", "naive", "assistance_mean_n")
    assert expert < naive


@pytest.mark.parametrize("op", OPERATORS)
def test_fixed_assistance_renders_more_than_assist_as_needed(runs: dict, op: str) -> None:  # type: ignore[type-arg]
    fixed = mean(runs, "fixed-assistance", op, "assistance_mean_n")
    assert fixed > mean(runs, "assist-as-needed", op, "assistance_mean_n")


def test_no_assistance_without_guidance(runs: dict) -> None:  # type: ignore[type-arg]
    for slug in ("full-teleoperation", "msae", "asme", "mostly-autonomous"):
        assert all(r["assistance_mean_n"] == 0.0 for op in OPERATORS for r in runs[slug, op])


def test_same_seed_same_output_to_the_last_digit() -> None:
    a = run_trial(PRESETS["assist-as-needed"], operator="naive", seed=7)
    b = run_trial(PRESETS["assist-as-needed"], operator="naive", seed=7)
    assert a.summary() == b.summary()
    assert a.samples == b.samples
