"""``sgm operator fit`` checked where it is heavy: interval coverage over repeated fits of known
profiles and how many trials a person needs for the fit to identify each field, headless and
through a live console (``sgm pilot``, ``sgm bridge --device simulated``); whether the
console's paths record what the twins simulate (:func:`paths`); a hesitant person told apart
from the naive one.

Coverage: each replicate records fresh trials of a known profile (seeds of its own), fits the
first 3, 6 and 10 of them (:data:`COUNTS`) from the stated base and asks, for every fitted
field, whether its 95 % interval holds the truth; a field the fit held (not identified) is
counted apart. About 95 % of the identified fits should cover. The figures are quoted in
docs/operators.md ("How many trials", "Coverage").

``python -m bench --only fit`` (``--quick``: fewer replicates and trials, no live console);
``SGM_BENCH_FITS`` replicates per headless part (10), ``SGM_BENCH_SESSIONS`` live sessions
through ``sgm pilot`` (3) and ``SGM_BENCH_BRIDGED`` through ``sgm bridge`` (2).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import secrets
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import httpx
from tqdm import tqdm

from app.control.paradigms import preset
from app.core.scene import Scene
from app.episode.port import PortSpec
from app.episode.trial import run_trial
from app.experiments.fit import (
    FITTED,
    FitResult,
    Recording,
    _jackknife,
    fit,
    read_database,
    recording,
    statistics,
    trial_events,
)
from app.operators.human import PROFILES, OperatorProfile
from app.pilot import run_pilot
from bench.serving import spawn_serve, wait_served

HZ = 50.0  # the headless recordings' rate (half the console's: the twins match it)
NAIVE = PROFILES["naive"]
HESITANT = dataclasses.replace(NAIVE, name="hesitant", hesitation_s=2 * NAIVE.hesitation_s)
TIMING = ("reaction_s", "hesitation_s", "search_s", "grasp_check_s")
COUNTS = (3, 6, 10)  # trials per person: each replicate's first n of its recordings


def _recorded(
    profile: OperatorProfile,
    seeds: Iterable[int],
    *,
    rate_hz: float = HZ,
    port: PortSpec | None = None,
) -> list[Recording]:
    """Headless full-teleoperation trials of ``profile``, one per seed (``port``: the hand on
    the bridge's simulated device)."""
    return [
        recording(
            f"seed {s}",
            run_trial(
                preset("full-teleoperation"), operator=profile, seed=s, rate_hz=rate_hz, port=port
            ).samples,
            scene=Scene(),
            port=port,
        )
        for s in seeds
    ]


@dataclasses.dataclass
class _Tally:
    covered: dict[str, int] = dataclasses.field(default_factory=dict)
    identified: dict[str, int] = dataclasses.field(default_factory=dict)
    confounded: int = 0
    fits: int = 0
    per_fit: list[int] = dataclasses.field(default_factory=list)  # fields identified, each fit

    def add(self, result: FitResult, truth: OperatorProfile) -> None:
        self.fits += 1
        self.confounded += bool(result.confounded)
        self.per_fit.append(len(result.estimates))
        for k, e in result.estimates.items():
            self.identified[k] = self.identified.get(k, 0) + 1
            ok = e.low <= getattr(truth, k) <= e.high
            self.covered[k] = self.covered.get(k, 0) + ok

    def rows(self, label: str) -> list[tuple[str, str]]:
        out = []
        n_cov = sum(self.covered.values())
        n_id = sum(self.identified.values())
        share = f"{n_cov}/{n_id} = {n_cov / n_id:.0%}" if n_id else "none identified"
        out.append((f"{label}: covered / identified estimates, all fields", share))
        got = sorted(self.per_fit)
        if got:
            spread = f"median {got[len(got) // 2]} (min {got[0]}, max {got[-1]}) of {len(FITTED)}"
            out.append((f"{label}: fields identified per fit", spread))
        for k in FITTED:
            i = self.identified.get(k, 0)
            c = self.covered.get(k, 0)
            out.append((f"{label}: {k} covered / identified (of {self.fits} fits)", f"{c}/{i}"))
        out.append((f"{label}: fits reporting fields not told apart", str(self.confounded)))
        return out


def _one(label: str, result: FitResult, truth: OperatorProfile) -> str:
    """One fit in a line, as it ends: a long run shows what it has so far."""
    missed = [k for k, e in result.estimates.items() if not e.low <= getattr(truth, k) <= e.high]
    return (
        f"{label}: {len(result.estimates)} identified, missed {', '.join(missed) or 'none'}; "
        f"held {', '.join(result.not_identified) or 'none'}; D {result.distance:.2f}"
    )


def coverage(
    truth: OperatorProfile,
    base: OperatorProfile,
    *,
    fits: int,
    label: str,
    counts: Sequence[int] = COUNTS,
) -> list[tuple[str, str]]:
    """``fits`` replicates, each on fresh headless recordings of ``truth``: the first n of
    them fitted from ``base`` for every n of ``counts`` (one progress bar over all fits)."""
    tallies = {n: _Tally() for n in counts}
    with tqdm(total=fits * len(counts), desc=label, unit="fit", file=sys.stderr) as bar:
        for r in range(fits):
            recs = _recorded(truth, [10_000 + 100 * r + i for i in range(max(counts))])
            for n in counts:
                res = fit(recs[:n], base=base, seed=r)
                tallies[n].add(res, truth)
                bar.write(_one(f"{label}, {n} trials, replicate {r}", res, truth), file=sys.stderr)
                bar.update()
    return [row for n in counts for row in tallies[n].rows(f"{label}, {n} trials")]


def hesitation(*, trials: int, fields: Sequence[str] = ()) -> list[tuple[str, str]]:
    """The naive and the hesitant person (twice the naive hesitation), same seeds, fitted from
    the naive base (``fields``: these only): is each one's hesitation interval clear of the
    other's value?"""
    out = []
    seeds = [20_000 + i for i in range(trials)]
    which = ", ".join(fields) if fields else "all fields"
    for person in tqdm(
        (NAIVE, HESITANT), desc=f"hesitation ({which})", unit="fit", file=sys.stderr
    ):
        res = fit(_recorded(person, seeds), base=NAIVE, seed=1, fields=fields)
        e = res.estimates.get("hesitation_s")
        if e is None:
            out.append((f"hesitation: {person.name}", "held: " + res.held["hesitation_s"]))
            continue
        other = HESITANT if person is NAIVE else NAIVE
        apart = not (e.low <= other.hesitation_s <= e.high)
        out.append(
            (
                f"hesitation_s of {person.name} (true {person.hesitation_s:g} s; {which})",
                f"{e.value:.2f} ({e.low:.2f}-{e.high:.2f}); "
                f"{'excludes' if apart else 'holds'} {other.name}'s {other.hesitation_s:g}",
            )
        )
    return out


# ---- through a live console ------------------------------------------------------------------


class _Console:
    """``sgm serve`` in a subprocess on a pilot database (no consent), its tokens random."""

    def __init__(self, folder: Path) -> None:
        self.experimenter, self.operator = secrets.token_hex(8), secrets.token_hex(8)
        self.db = f"sqlite:///{folder / 'pilot.sqlite'}"
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.url = f"http://127.0.0.1:{port}"
        env = {
            **os.environ,
            "SGM_EXPERIMENTER_TOKEN": self.experimenter,
            "SGM_OPERATOR_TOKEN": self.operator,
            "SGM_DATABASE_URL": self.db,
            "SGM_REQUIRE_CONSENT": "0",
        }
        self.proc = spawn_serve(port, "--viser-port", "0", env=env)
        wait_served(self.url, self.proc)

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=20)


def _pilot_session(
    c: _Console, profile: OperatorProfile, *, trials: int, code: str, seed: int
) -> int:
    out = asyncio.run(
        run_pilot(
            c.url,
            experimenter_token=c.experimenter,
            operator_token=c.operator,
            profile=profile,
            code=code,
            trials_per_paradigm=trials,
            paradigms=["full-teleoperation"],
            seed=seed,
        )
    )
    return int(out["session_id"])


def _bridge_session(c: _Console, profile: str, *, trials: int, code: str, seed: int) -> int:
    head = {"Authorization": f"Bearer {c.experimenter}"}
    with httpx.Client(base_url=c.url, headers=head, timeout=60) as h:
        pid = h.post("/api/participants", json={"code": code, "expertise": profile}).json()["id"]
        body = {
            "participant_id": pid,
            "trials_per_paradigm": trials,
            "order": "fixed",
            "paradigms": ["full-teleoperation"],
        }
        session = h.post("/api/sessions", json=body).json()
        for slot in session["schedule"]:
            h.post(f"/api/trials/{slot['id']}/start").raise_for_status()
            bridge = [sys.executable, "-m", "app.cli", "bridge", "--device", "simulated"]
            bridge += ["--operator", profile, "--seed", str(seed + slot["index"])]
            bridge += ["--url", c.url, "--token", c.operator, "--json"]
            subprocess.run(bridge, check=True, stdout=subprocess.DEVNULL)
            while h.get(f"/api/trials/{slot['id']}").json()["status"] == "running":
                time.sleep(0.2)
    return int(session["id"])


def live(
    *, sessions: int, bridged: int, counts: Sequence[int] = COUNTS, who: str = "expert"
) -> list[tuple[str, str]]:
    """A built-in person recorded through a live console, ``sessions`` times by ``sgm pilot``
    and ``bridged`` times through ``sgm bridge --device simulated`` (``max(counts)`` trials a
    session, seeds 1 + 100 r on), the first n trials of each fitted from its own base."""
    truth = PROFILES[who]
    n_max = max(counts)
    tallies = {(how, n): _Tally() for how in ("pilot", "bridge") for n in counts}
    with tempfile.TemporaryDirectory() as tmp:
        console = _Console(Path(tmp))
        recorded: list[tuple[str, int]] = []
        try:
            with tqdm(total=sessions + bridged, desc=f"live {who}", unit="session") as bar:
                for r in range(sessions):
                    code, seed = f"bench-pilot-{r}", 1 + 100 * r
                    sid = _pilot_session(console, truth, trials=n_max, code=code, seed=seed)
                    recorded.append(("pilot", sid))
                    bar.update()
                for r in range(bridged):
                    code, seed = f"bench-bridge-{r}", 1 + 100 * r
                    sid = _bridge_session(console, who, trials=n_max, code=code, seed=seed)
                    recorded.append(("bridge", sid))
                    bar.update()
        finally:
            console.close()
        with tqdm(total=len(recorded) * len(counts), desc=f"live {who} fits", unit="fit") as bar:
            for how, sid in recorded:
                recs = sorted(read_database(console.db, session=sid), key=_trial_id)
                for n in counts:
                    res = fit(recs[:n], base=truth, seed=0)
                    tallies[how, n].add(res, truth)
                    bar.write(
                        _one(f"{how} {who}, {n} trials, session {sid}", res, truth), file=sys.stderr
                    )
                    bar.update()
    return [
        row
        for (how, n), tally in tallies.items()
        if tally.fits
        for row in tally.rows(f"{how} {who}, {n} trials")
    ]


def paths(*, sessions: int = 2, trials: int = 10, who: str = "expert") -> list[tuple[str, str]]:
    """Do the console's paths record what the twins simulate? ``sessions`` ``sgm pilot``
    sessions and one ``sgm bridge --device simulated`` session of ``trials`` trials (fresh
    seeds, 201 + 100 r), their pooled statistics against headless trials of other seeds, twice
    as many (the static hand for the pilot, the bridge's device port for the bridge): each
    statistic's difference in standard errors (jackknife over trials, both sides)."""
    truth = PROFILES[who]
    with tempfile.TemporaryDirectory() as tmp:
        console = _Console(Path(tmp))
        try:
            pilot = [
                _pilot_session(console, truth, trials=trials, code=f"paths-{r}", seed=201 + 100 * r)
                for r in tqdm(range(sessions), desc="pilot sessions", unit="session")
            ]
            bridge = _bridge_session(console, who, trials=trials, code="paths-b", seed=201)
        finally:
            console.close()
        recorded = {
            "pilot": [r for sid in pilot for r in read_database(console.db, session=sid)],
            "bridge": read_database(console.db, session=bridge),
        }
    rows = []
    for how, recs in recorded.items():
        port = PortSpec() if how == "bridge" else None
        seeds = range(30_000, 30_000 + 2 * len(recs))
        head = _recorded(truth, tqdm(seeds, desc=f"headless for {how}"), rate_hz=100.0, port=port)
        live_ev = [trial_events(r.samples, r.scene) for r in recs]
        head_ev = [trial_events(r.samples, r.scene) for r in head]
        s_live, s_head = statistics(live_ev, base=truth), statistics(head_ev, base=truth)
        j_live, j_head = _jackknife(live_ev, truth), _jackknife(head_ev, truth)
        for k in FITTED:
            if k in s_live and k in s_head:
                z = (s_live[k] - s_head[k]) / max(math.hypot(j_live[k], j_head[k]), 1e-12)
                rows.append(
                    (
                        f"{how} {who} ({len(recs)} trials) against headless ({len(head)}): {k}",
                        f"{s_live[k]:.4g} +- {j_live[k]:.2g} vs {s_head[k]:.4g} +- "
                        f"{j_head[k]:.2g}, z {z:+.2f}",
                    )
                )
    return rows


def _trial_id(rec: Recording) -> int:
    return int(rec.label.removeprefix("trial "))


def run(*, quick: bool = False) -> list[tuple[str, str]]:
    """The figures: coverage and trials needed (headless expert), the live paths, the
    hesitant person."""
    fits = 2 if quick else int(os.environ.get("SGM_BENCH_FITS", "10"))
    expert = PROFILES["expert"]
    parts = [
        lambda: coverage(
            expert, expert, fits=fits, label="expert", counts=(3,) if quick else COUNTS
        ),
        lambda: hesitation(trials=4, fields=TIMING),
    ]
    if not quick:
        sessions = int(os.environ.get("SGM_BENCH_SESSIONS", "3"))
        bridged = int(os.environ.get("SGM_BENCH_BRIDGED", "2"))
        parts += [
            lambda: live(sessions=sessions, bridged=bridged),
            lambda: paths(),
            lambda: hesitation(trials=10),  # the count "How many trials" asks of naive-like people
        ]
    rows: list[tuple[str, str]] = []
    for part in parts:
        got = part()
        for label, value in got:  # as each part ends: a long run shows what it has so far
            print(f"  {label:<78} {value}", file=sys.stderr, flush=True)
        rows += got
    return rows


if __name__ == "__main__":
    for label, value in run(quick="--quick" in sys.argv):
        print(f"{label:<78} {value}")
