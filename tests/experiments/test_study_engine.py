"""The engine: the same records in-process, on a process pool, on Dask and on the batch engine;
resume after Ctrl-C."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.experiments.engine import Record, RunSpec, load_cache, run, run_specs
from app.experiments.spec import StudySpec, parse_study


def small() -> StudySpec:
    """2 factors x 2 reps of short trials (a few seconds of simulated time each)."""
    return parse_study(
        {
            "name": "small",
            "paradigms": ["assist-as-needed"],
            "operators": ["naive"],
            "reps": 2,
            "fixed": {"max_time_s": 4.0},
            "factors": [
                {"path": "aan.f_max", "levels": [3.0, 7.0]},
                {"path": "aan.xi_s", "levels": [1.0, 3.0]},
            ],
        }
    )


def _summaries(records: list[Record]) -> list[object]:
    return [(r["run"]["index"], r["key"], r["summary"]) for r in records]


@pytest.fixture(scope="module")
def reference() -> list[Record]:
    return run(run_specs(small()), workers=1).records


def test_runs_are_deterministic_and_differ_between_cells(reference: list[Record]) -> None:
    assert len(reference) == 8
    again = run(run_specs(small()), workers=1).records
    assert _summaries(again) == _summaries(reference)
    lengths = {r["summary"]["trajectory_length_m"] for r in reference}
    assert len(lengths) > 1  # seeds and factors really reach the trial


def test_process_pool_gives_identical_results(reference: list[Record]) -> None:
    out = run(run_specs(small()), workers=2)
    assert out.executed == 8
    assert _summaries(out.records) == _summaries(reference)


def test_the_batch_engine_gives_identical_results(reference: list[Record]) -> None:
    """N at a time, each run draws its own stream's numbers (app/core/draws.py): the very
    trials, to the bit, with the same keys."""
    out = run(run_specs(small()), workers=1, engine="batch")
    assert out.backend == "batch" and out.executed == 8
    assert {r["run"]["engine"] for r in out.records} == {"batch"}
    assert _summaries(out.records) == _summaries(reference)


@pytest.mark.slow
def test_dask_cluster_gives_identical_results(reference: list[Record]) -> None:
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        out = run(run_specs(small()), scheduler=client)
    assert out.backend == "dask" and out.executed == 8
    assert _summaries(out.records) == _summaries(reference)


def test_an_interrupted_study_resumes_with_only_the_missing_runs(
    tmp_path: Path, reference: list[Record]
) -> None:
    cache = tmp_path / "cache.jsonl"
    seen: list[str] = []

    def stop_after_three(rec: Record) -> None:
        seen.append(rec["key"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(run_specs(small()), workers=1, cache=cache, on_result=stop_after_three)
    lines = cache.read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(line)["key"] in seen for line in lines)

    ran: list[str] = []
    out = run(run_specs(small()), workers=1, cache=cache, on_result=lambda r: ran.append(r["key"]))
    assert out.executed == 5 and out.cached == 3
    assert not set(ran) & set(seen)
    assert len(cache.read_text().splitlines()) == 8
    assert _summaries(out.records) == _summaries(reference)
    assert run(run_specs(small()), workers=1, cache=cache).executed == 0


def test_a_torn_cache_line_is_ignored_and_rerun(tmp_path: Path, reference: list[Record]) -> None:
    cache = tmp_path / "cache.jsonl"
    good = [json.dumps(r) for r in reference[:2]]
    cache.write_text("\n".join(good) + "\n" + good[0][: len(good[0]) // 2])  # a crash mid-write
    assert len(load_cache(cache)) == 2
    out = run(run_specs(small()), workers=1, cache=cache)
    assert out.executed == 6
    assert len(load_cache(cache)) == 8
    assert _summaries(out.records) == _summaries(reference)


def test_the_key_is_the_content_not_the_position() -> None:
    a = run_specs(small())[0]
    moved = RunSpec(**{f: getattr(a, f) for f in a.__slots__} | {"index": 99, "cell": 7})
    assert moved.key() == a.key()
    other = RunSpec(**{f: getattr(a, f) for f in a.__slots__} | {"seed": a.seed + 1})
    assert other.key() != a.key()


def test_an_operator_field_is_a_factor_on_every_engine() -> None:
    """``operator.*`` paths set the run's profile (its name stays, the value goes with the run):
    the scalar path and the batch give the same trials, and a level out of the field's range is
    refused as the study file is read."""
    from app.episode.params import split_operator
    from app.experiments.engine import trial
    from app.experiments.spec import StudyFileError
    from app.operators.human import PROFILES

    study = {
        "name": "depth",
        "paradigms": ["assist-as-needed"],
        "operators": ["naive"],
        "reps": 1,
        "fixed": {"max_time_s": 4.0, "operator.arrival_dwell_s": 0.5},
        "factors": [{"path": "operator.depth_compression", "levels": [0.0, 0.5]}],
    }
    runs = run_specs(parse_study(study))
    for r in runs:
        _, profile = split_operator(dict(r.params), PROFILES["naive"])
        level = dict(r.levels)["operator.depth_compression"]
        assert profile.depth_compression == level and profile.arrival_dwell_s == 0.5
        assert profile.name == "naive" and trial(r).operator == "naive"
    alone = run(runs, workers=1).records
    batch = run(runs, workers=1, engine="batch")
    assert batch.backend == "batch" and _summaries(batch.records) == _summaries(alone)
    bad = {**study, "factors": [{"path": "operator.depth_compression", "levels": [0.0, 2.0]}]}
    with pytest.raises(StudyFileError, match=r"operator\.depth_compression: must be >= 0"):
        parse_study(bad)
