"""``sgm operator fit``: parameters recovered from trials simulated with known values, the
statistics of a trial, and bad input refused in one line that says what to do."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine

from app.cli import main
from app.control.paradigms import preset
from app.control.tick import ControlConfig
from app.core.scene import Scene
from app.episode.samples import Sample, to_csv
from app.episode.trial import run_trial
from app.experiments.fit import (
    FITTED,
    NOISE_RATIO,
    FitError,
    _axis,
    _covariance,
    _information,
    _jackknife,
    fit,
    recording,
    statistics,
    trial_events,
)
from app.lab.db import (
    Participant,
    StudySession,
    Trial,
    insert_samples,
    make_engine,
    session_factory,
    transaction,
)
from app.operators import PROFILES, load_profile
from app.operators.human import OperatorProfile

BASE = PROFILES["expert"]
# known values away from the base: a slower Fitts' law, a longer device travel and a primary
# submovement that falls short
TRUE = dataclasses.replace(
    BASE, name="truth", fitts_a=0.5, fitts_b=0.35, device_max=0.06, primary_gain=0.85
)


def _samples(profile: OperatorProfile, seed: int) -> list[Sample]:
    # 50 Hz: half the ticks of the console's rate, so the test stays cheap; the twins match it
    return run_trial(
        preset("full-teleoperation"), operator=profile, seed=seed, rate_hz=50.0
    ).samples


@pytest.fixture(scope="module")
def recorded() -> list[list[Sample]]:
    return [_samples(TRUE, 100 + s) for s in range(4)]


# the fields the suite's seeded fit recovers (the cheap ones: the submovements' statistics);
# every field of FITTED over many fits is bench/bench_fit.py's (docs/operators.md, "Coverage")
QUICK = ("fitts_a", "fitts_b", "device_max", "primary_gain")


def test_fitted_fields_are_recovered_within_their_intervals(
    recorded: list[list[Sample]],
) -> None:
    """Headless recordings of a person off the base in the submovement fields: each has the
    truth in its 95 % interval (one seeded fit of those fields)."""
    recs = [recording(f"t{i}", s, scene=Scene()) for i, s in enumerate(recorded)]
    result = fit(recs, base=BASE, reps=1, iterations=3, seed=2, fields=QUICK)
    assert set(result.estimates) == set(QUICK), result.held
    for k, e in result.estimates.items():
        true = getattr(TRUE, k)
        assert e.low <= true <= e.high, (k, e, true)
        assert e.low <= e.value <= e.high
    # the others stay at the base, each with its reason
    for k, why in result.held.items():
        assert getattr(result.profile, k) == getattr(BASE, k) and why
    assert result.profile.name == "fitted"


def test_a_field_at_zero_is_a_value_the_search_takes() -> None:
    """The impairment fields are 0 in the built-ins: searched as log(value + shift), the base
    is a point of the search and the bounds are the field's valid range."""
    a = _axis("depth_reversal", BASE)
    assert a.value(a.u0) == 0.0 and a.value(a.lo) == 0.0
    assert 0.9 < a.value(a.hi) <= 1.0
    g = _axis("fitts_b", BASE)
    assert g.value(g.u0) == pytest.approx(BASE.fitts_b) and g.value(g.lo) > 0.0


def test_twice_the_naive_hesitation_is_told_apart_by_its_statistic() -> None:
    """The pauses between submovements: a reaction plus an exponential hesitation, so their
    spread is the hesitation's. The same seeds, the naive person and one with twice its
    hesitation: the statistic moves by well over two of its standard errors (by chance: p <
    0.013), the other timing statistics by much less."""
    naive = PROFILES["naive"]
    hesitant = dataclasses.replace(naive, name="hesitant", hesitation_s=2 * naive.hesitation_s)
    seeds = (300, 301, 302)
    events = {
        p.name: [trial_events(_samples(p, s), Scene()) for s in seeds] for p in (naive, hesitant)
    }
    st = {k: statistics(v, base=naive) for k, v in events.items()}
    se = {k: _jackknife(v, naive)["hesitation_s"] for k, v in events.items()}
    moved = st["hesitant"]["hesitation_s"] - st["naive"]["hesitation_s"]
    assert moved > 2.5 * math.hypot(se["naive"], se["hesitant"]), (st, se)
    # the statistics of the other timing fields move by much less, relative to their size
    for k in ("grasp_check_s", "search_s"):
        assert abs(st["hesitant"][k] / st["naive"][k] - 1) < 0.2, k


@pytest.mark.parametrize("seed", range(5))
def test_the_twins_noise_in_the_jacobian_is_not_taken_for_information(seed: int) -> None:
    """A field with no effect whose Jacobian column holds only the twins' noise: J' W J alone
    makes it look identified (a tight interval), the noise's share N says it is not. A field
    with a real effect keeps its interval. Synthetic J (11 statistics, 2 fields, 20 twins)
    drawn with the noise the twins' leave-one-out replicates show."""
    rng = np.random.default_rng(seed)
    n, m, sigma = 20, 11, 0.3
    true = np.zeros((m, 2))
    true[:, 0] = np.linspace(0.5, 1.5, m)  # the first field moves every statistic
    jac = true + rng.normal(0.0, sigma, (m, 2))
    # leave-one-out replicates whose jackknife spread is sigma: (n - 1) / n * n * sd^2
    left = jac + rng.normal(0.0, sigma / math.sqrt(n - 1), (n, m, 2))
    w = np.full(m, 1.0 / 0.1**2)
    information, noise = _information(jac, w, left)
    ratio = np.diag(information) / np.diag(noise)
    # expected 1 + mean(effect^2) / sigma^2, about 13: the real effect stands above the noise
    assert ratio[0] > 2 * NOISE_RATIO
    assert ratio[1] < NOISE_RATIO  # pure noise: about 1
    naive_sd = np.sqrt(np.diag(np.linalg.inv(information)))
    assert naive_sd[1] < 1.0  # without N the noise column passes as identified
    cov, noisy = _covariance(information, noise)
    assert list(noisy) == [False, True]
    assert math.isinf(cov[1, 1])  # no bound: held
    # the real field's interval as if the noise column were not there (it lends none)
    alone = 1.0 / math.sqrt(information[0, 0] - noise[0, 0])
    assert math.sqrt(cov[0, 0]) == pytest.approx(alone)


def test_statistics_come_from_the_samples_alone(recorded: list[list[Sample]]) -> None:
    events = trial_events(recorded[0], Scene())
    assert len(events.bumps) >= 3 and events.grip_checks and events.release_checks
    assert all(b.end > b.onset and b.peak > 0 for b in events.bumps)
    st = statistics([events], base=BASE)
    assert st["device_max"] == pytest.approx(TRUE.device_max, rel=0.1)
    # the same samples read back from CSV (floats to 9 significant digits) give the same
    # statistics, to those digits
    again = statistics([trial_events(_csv_round_trip(recorded[0]), Scene())], base=BASE)
    assert again.keys() == st.keys()
    for k, v in st.items():
        assert again[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k


def _csv_round_trip(samples: list[Sample]) -> list[Sample]:
    from app.episode.samples import from_csv

    return from_csv(to_csv(samples, 2))


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_fits_samples_csv_and_writes_a_profile(
    tmp_path: Path, recorded: list[list[Sample]], capsys: pytest.CaptureFixture[str]
) -> None:
    files = []
    for i, s in enumerate(recorded[:2]):
        f = tmp_path / f"t{i}.csv"
        f.write_text(to_csv(s, 2))
        files.append(str(f))
    out_file = tmp_path / "me.json"
    argv = ["operator", "fit", "--samples", *files, "--base", "expert", "--reps", "1"]
    code, out, err = _run([*argv, "--iterations", "0", "--json", "--out", str(out_file)], capsys)
    assert code == 0, err
    data = json.loads(out)
    assert set(data["estimates"]) <= set(FITTED) and "hand_stiffness" in data["held"]
    assert set(data["estimates"]) | set(data["held"]) >= set(FITTED)
    profile = load_profile(out_file)
    assert profile.name == "fitted" and profile.hand_stiffness == BASE.hand_stiffness
    code, out, err = _run(["simulate", "--operator", str(out_file), "--max-time", "1"], capsys)
    assert code == 0, err
    # the text says over how many statistics the distance is summed: all that were matched
    code, out, err = _run([*argv, "--iterations", "0"], capsys)
    assert code == 0, err
    assert f"over {len(data['observed'])} statistics" in out.splitlines()[0]


def _database(tmp_path: Path, samples: list[Sample]) -> tuple[str, int, int]:
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    engine: Engine = make_engine(url)
    with transaction(session_factory(engine)) as s:
        p = Participant(code="P1", expertise="naive")
        ss = StudySession(
            participant=p, paradigms='["full-teleoperation"]', trials_per_paradigm=1, order="fixed"
        )
        t = Trial(
            session=ss,
            index=0,
            paradigm="full-teleoperation",
            status="completed",
            n_items=2,
            scene=Scene().model_dump_json(),
        )
        s.add_all([p, ss, t])
        s.flush()
        insert_samples(s, [(t.id, i, x) for i, x in enumerate(samples)])
        ids = (t.id, ss.id)
    engine.dispose()
    return url, *ids


def test_cli_reads_trials_and_sessions_from_the_database(
    tmp_path: Path,
    recorded: list[list[Sample]],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    url, trial_id, session_id = _database(tmp_path, recorded[0])
    monkeypatch.setenv("SGM_DATABASE_URL", url)
    fast = ["--base", "expert", "--reps", "1", "--iterations", "0", "--json"]
    code, out, err = _run(["operator", "fit", "--trial", str(trial_id), *fast], capsys)
    assert code == 0, err
    assert json.loads(out)["trials"] == [f"trial {trial_id}"]
    code, out, err = _run(["operator", "fit", "--session", str(session_id), *fast[:-1]], capsys)
    assert code == 0, err
    assert "fitted to 1 trial(s), base expert" in out and "fitts_b" in out
    assert "held at the base's value" in out and "  hand_stiffness = 250:" in out
    # one trial and one twin cannot show a statistic's spread: every field is held, named,
    # and the output points to how many trials to record (never the 2 % floor's tight
    # intervals, which one recorded trial used to get)
    assert "11 of 11 fields not identified from 1 trial(s)" in out, out
    assert "docs/operators.md 'How many trials' says how many to record" in out
    assert "  fitts_b = 0.25: not identified by these trials (1 trial(s) and 1 twin(s)" in out
    code, _, err = _run(["operator", "fit", "--trial", "999", *fast], capsys)
    assert code == 2 and "no trial 999" in err and "check the id" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = _run(["operator", "fit", "--session", "999", *fast], capsys)
    assert code == 2 and "no session 999" in err


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        ([], "one of the arguments --trial --session --samples is required"),
        (["--trial", "x"], "expected a whole number"),
        (["--samples", "a.csv", "--base", "nobody"], "unknown operator 'nobody'"),
        (["--samples", "a.csv", "--name", "expert"], "built-in profile's name"),
        (["--samples", "a.csv", "--fields", "fitts_a,nobody"], "unknown field 'nobody'"),
    ],
)
def test_bad_arguments_are_one_line(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(["operator", "fit", *argv], capsys)
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_bad_files_are_one_line(
    tmp_path: Path,
    recorded: list[list[Sample]],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    lines = to_csv(recorded[0][:50], 2).splitlines()
    header = lines[0].split(",")
    cut = header.index("device_x")
    broken = tmp_path / "broken.csv"
    broken.write_text(
        "\n".join(",".join(r.split(",")[:cut] + r.split(",")[cut + 3 :]) for r in lines) + "\n"
    )
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    cases = [
        (broken, "missing column(s) device_x, device_y, device_z; give a samples CSV"),
        (empty, "empty file"),
        (tmp_path / "none.csv", "cannot read"),
    ]
    for path, says in cases:
        code, _, err = _run(["operator", "fit", "--samples", str(path)], capsys)
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    missing = tmp_path / "none.sqlite"  # not made by looking for a trial in it
    monkeypatch.setenv("SGM_DATABASE_URL", f"sqlite:///{missing}")
    code, _, err = _run(["operator", "fit", "--trial", "1"], capsys)
    assert code == 2 and "no database at" in err and not missing.exists()


def test_no_trials_and_trials_without_driving_are_refused(recorded: list[list[Sample]]) -> None:
    with pytest.raises(FitError, match="no recorded trials"):
        fit([], base=BASE)
    still = [
        dataclasses.replace(s, device_vector=(0.0, 0.0, 0.0), gripper=False, grasped=False)
        for s in recorded[0]
    ]
    with pytest.raises(FitError, match="operator drove the robot"):
        fit([recording("still", still, scene=Scene())], base=BASE)
    switched = [*recorded[0][:20], dataclasses.replace(recorded[0][20], paradigm="msae")]
    with pytest.raises(FitError, match="paradigm changed"):
        recording("switch", switched, scene=Scene())


def test_the_twin_has_the_recorded_scene_paradigm_and_rate() -> None:
    r = run_trial(preset("msae"), operator=BASE, seed=1, rate_hz=50.0, max_time_s=2.0)
    rec = recording("x", r.samples, scene=ControlConfig().scene)
    assert rec.paradigm == preset("msae") and rec.rate_hz == pytest.approx(50.0)


# the depth impairment's statistics, each with its field moved from the expert's value (the
# expert's trials are short); the same seeds for both, so a difference is the field's
IMPAIRED = {
    "depth_compression": 0.26,
    "arrival_dwell_s": 1.0,
    "depth_reversal": 0.5,
    "primary_gain": 0.7,
}


@pytest.fixture(scope="module")
def impairment_stats() -> dict[str, tuple[dict[str, float], dict[str, float]]]:
    seeds = range(200, 203)

    def of(profile: OperatorProfile) -> dict[str, float]:
        return statistics([trial_events(_samples(profile, s), Scene()) for s in seeds], base=BASE)

    base = of(BASE)
    return {k: (base, of(dataclasses.replace(BASE, name=k, **{k: v}))) for k, v in IMPAIRED.items()}


@pytest.mark.parametrize("field", sorted(IMPAIRED))
def test_each_impairment_statistic_follows_its_field(
    field: str, impairment_stats: dict[str, tuple[dict[str, float], dict[str, float]]]
) -> None:
    """On headless recordings: the statistic named after a field moves the way the field does
    (up, or down for the primary submovement's gain below 1), by a clear margin."""
    base, moved = impairment_stats[field]
    if IMPAIRED[field] > getattr(BASE, field):
        assert moved[field] > 1.2 * base[field], (base[field], moved[field])
    else:
        assert moved[field] < 0.9 * base[field], (base[field], moved[field])


def test_a_bridged_trial_gets_twins_with_the_bridge_device(
    tmp_path: Path, recorded: list[list[Sample]]
) -> None:
    """A bridge reports its device's link once a second (a ``device_link`` event): that trial's
    twins hold the bridge's device port, whose handle shapes the recorded travel; a trial
    without one keeps the static hand."""
    from app.episode.port import PortSpec
    from app.experiments.fit import read_database
    from app.lab.db import EventRow

    url, trial_id, session_id = _database(tmp_path, recorded[0][:200])
    (plain,) = read_database(url, trials=[trial_id])
    assert plain.port is None
    engine = make_engine(url)
    with transaction(session_factory(engine)) as s:
        s.add(EventRow(trial_id=trial_id, kind="device_link", data="{}"))
    engine.dispose()
    (bridged,) = read_database(url, session=session_id)
    assert bridged.port == PortSpec()
