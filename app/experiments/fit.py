"""Fitting the simulated operator to recorded trials: ``sgm operator fit``.

Simulation-based indirect inference (docs/operators.md, "Method"). Three separate pieces,
each a pure function of its input:

* :func:`trial_events` reads one trial's samples into the events a person leaves in them:
  submovements (runs of device travel: duration, amplitude, peak), the pauses between them,
  the latencies around the gripper and grasp buttons, the error of each large submovement's
  travel against the goal and the tip-goal distance when the gripper closes.
* :func:`statistics` pools the events of several trials into one number per parameter, each
  led by that parameter (Fitts' regression for ``fitts_a`` and ``fitts_b``, the stretched
  moves' peak travel for ``device_max``, ...), so the map from log-parameters to
  log-statistics is near linear and near diagonal.
* :func:`fit` finds the profile whose simulated twins of the recorded trials (same scene,
  paradigm and control rate, common random numbers across candidates) give the recorded
  statistics: Gauss-Newton on the standardized distance, the covariance from its curvature.

The simulation lives in :mod:`app.episode.trial`, which is above :mod:`app.operators` in the
layers; so the fit is here, and ``sgm operator fit`` is registered by :mod:`.fit_cli`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import re
import statistics as stats
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.control.mapping import DEFAULT_MAPPINGS
from app.control.paradigms import PRESETS, Paradigm, ParadigmError, blended
from app.control.tick import ControlConfig
from app.core.scene import Scene
from app.core.vectors import Vec3
from app.episode.port import PortSpec
from app.episode.samples import SCHEMA, Sample
from app.episode.trial import run_trial
from app.operators.human import _SIGHT, OperatorProfile
from app.operators.profiles import FIELDS


class FitError(ValueError):
    """Input the fit cannot use; the message says what to do instead."""


# ----------------------------------------------------------------------------------------------
# Recorded trials


@dataclass(frozen=True, slots=True, kw_only=True)
class Recording:
    """One recorded trial and what its simulated twin needs: the scene, paradigm and rate,
    and the device port when a bridge's device carried the hand (``sgm bridge``: the handle's
    mass and spring shape the recorded travel, so the twin holds the same device)."""

    label: str
    samples: Sequence[Sample] = field(repr=False)
    scene: Scene
    paradigm: Paradigm
    rate_hz: float
    port: PortSpec | None = None


def recording(
    label: str, samples: Sequence[Sample], *, scene: Scene, port: PortSpec | None = None
) -> Recording:
    """A :class:`Recording` from samples: the paradigm and rate are read from them.

    A trial whose paradigm changed while it ran (live switches) has no single twin to
    simulate, so it is refused; so is a trial too short to show anything.
    """
    if len(samples) < 10:
        raise FitError(f"{label}: only {len(samples)} samples; fit recorded trials that ran")
    names = {s.paradigm for s in samples}
    alphas = {s.alpha for s in samples}
    if len(names) > 1 or len(alphas) > 1:
        raise FitError(
            f"{label}: the paradigm changed during the trial ({', '.join(sorted(names))}); "
            "fit trials that ran one paradigm throughout"
        )
    name, alpha = samples[0].paradigm, samples[0].alpha
    if name in PRESETS:
        paradigm = PRESETS[name]
    else:
        guided = any(s.force != (0.0, 0.0, 0.0) for s in samples)
        if guided:
            raise FitError(
                f"{label}: paradigm {name!r} with guidance cannot be told from the samples; "
                "fit trials of the preset paradigms"
            )
        try:
            paradigm = blended(list(alpha), "none")
        except ParadigmError as exc:
            raise FitError(f"{label}: {exc}") from None
    if len(scene.items) != len(samples[0].items):
        raise FitError(
            f"{label}: the samples have {len(samples[0].items)} items, the scene "
            f"{len(scene.items)}; give the scene the trial ran (--scene)"
        )
    dts = sorted(b.t - a.t for a, b in itertools.pairwise(samples[:201]))
    dt = dts[len(dts) // 2]
    if not dt > 0:
        raise FitError(f"{label}: the sample times do not increase")
    return Recording(
        label=label,
        samples=samples,
        scene=scene,
        paradigm=paradigm,
        rate_hz=round(1.0 / dt, 6),
        port=port,
    )


# ----------------------------------------------------------------------------------------------
# Events of one trial

MOVING = 5e-4  # m of device travel: a submovement is a run above it (the haptic deadzone is 1 mm)
LARGE_M = 0.08  # a submovement starting this far from its goal shows the distance-scaled noise
# "beside the goal": within the reach of a few corrections (60 mm), on it or off it (a person
# who believes the tip arrived holds it where it is); a depth gap below DEPTH_GAP_M has no
# direction to get wrong
BESIDE_M = 0.060
DEPTH_GAP_M = 0.010
G_RATE = DEFAULT_MAPPINGS["haptic"].rate_gain  # the console's m/s per m of device travel


@dataclass(frozen=True, slots=True)
class Bump:
    """One submovement: onset and end time, amplitude in device travel (m s), peak travel."""

    onset: float
    end: float
    amp_dev: float
    peak: float


@dataclass(slots=True)
class TrialEvents:
    """The events of one trial that the statistics are made of (all times in s, lengths m)."""

    bumps: list[Bump] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)  # movement end -> next onset, same goal
    grip_latency: list[float] = field(default_factory=list)  # last movement end -> gripper on
    grip_checks: list[float] = field(default_factory=list)  # gripper on -> grasped on
    release_checks: list[float] = field(default_factory=list)  # gripper off -> grasped off
    searches: list[float] = field(default_factory=list)  # grasped on / off -> next onset
    along: list[float] = field(default_factory=list)  # large moves: error along the sight / d0
    across_1: list[float] = field(default_factory=list)  # ... across it (x), / d0
    across_2: list[float] = field(default_factory=list)  # ... across it (the third axis), / d0
    grip_dist: list[float] = field(default_factory=list)  # tip-goal distance, gripper closing
    # the depth impairment (owned axes only): at each closing of the gripper, the tip's error
    # along the line of sight and across it; the time per trial held still near the goal;
    # per correction with a depth gap, whether its depth travel went the wrong way (1) or not
    # (0); per first submovement toward a new goal, its travel / the distance to the goal
    end_along: list[float] = field(default_factory=list)
    end_across: list[float] = field(default_factory=list)
    settled_off: list[float] = field(default_factory=list)
    depth_turns: list[float] = field(default_factory=list)
    primary: list[float] = field(default_factory=list)


# across the line of sight: x, and the axis perpendicular to x and the sight
_ACROSS_1: Vec3 = (1.0, 0.0, 0.0)
_ACROSS_2: Vec3 = (0.0, -_SIGHT[2], _SIGHT[1])


def _dot(a: Vec3, b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def trial_events(samples: Sequence[Sample], scene: Scene) -> TrialEvents:
    """The events a person leaves in one trial's samples (see :class:`TrialEvents`).

    The operator's goal is read from the task, not from the controller: the grasp point of
    the next cube until it is grasped, then its target's place point (as the operator sees
    the scene). Submovements are runs of device travel above :data:`MOVING`. A large one's
    error is where its travel (times the console's rate gain) would have taken the tip from
    where it started, against the goal: perception and motor noise, free of the robot's lag.
    """
    ev = TrialEvents()
    if len(samples) < 2:
        return ev
    dt = samples[1].t - samples[0].t
    owns_all = all(a < 1.0 for a in samples[0].alpha)
    item = 0

    def goal(grasped: bool) -> Vec3:
        i = min(item, len(scene.items) - 1)
        return scene.target_place_point(i) if grasped else scene.item_grasp_point(i)

    settled = 0.0  # s held still beside the goal, this trial
    first = True  # the next submovement is the first toward a new goal
    onset: Sample | None = None  # the sample a submovement started at, while it runs
    acc = [0.0, 0.0, 0.0]
    peak = 0.0
    last_end: float | None = None  # end of the last movement toward the current goal
    # a new goal appeared then; the next onset ends it. Not the trial's start: that is the
    # experimenter's click, and a live operator's client (or a bridge) attaches after it
    searching: float | None = None
    moved = False  # a movement since the gripper closed (then the grasp check is not clean)
    on_at: float | None = None  # the gripper closed / opened last
    off_at: float | None = None
    prev = samples[0]
    for s in samples:
        d = s.device_vector
        norm = math.sqrt(_dot(d, d))
        if owns_all and onset is None and norm <= MOVING:
            off = math.dist(s.tip, goal(s.grasped))
            if off < BESIDE_M:
                settled += dt
        if norm > MOVING and onset is None:
            onset, acc, peak, moved = s, [0.0, 0.0, 0.0], 0.0, True
            if searching is not None:
                ev.searches.append(s.t - searching)
                searching = None
            elif last_end is not None:
                ev.gaps.append(s.t - last_end)
        if onset is not None:
            for i in range(3):
                acc[i] += d[i] * dt
            peak = max(peak, norm)
            if norm <= MOVING:
                ev.bumps.append(Bump(onset.t, s.t, math.sqrt(_dot(acc, acc)), peak))  # type: ignore[arg-type]
                g = goal(onset.grasped)
                aim = [g[i] - onset.tip[i] for i in range(3)]
                d0 = math.sqrt(_dot(aim, aim))  # type: ignore[arg-type]
                if owns_all and first and d0 > LARGE_M:
                    ev.primary.append(G_RATE * math.sqrt(_dot(acc, acc)) / d0)  # type: ignore[arg-type]
                elif owns_all and not first and abs(_dot(aim, _SIGHT)) > DEPTH_GAP_M:  # type: ignore[arg-type]
                    wrong = _dot(acc, _SIGHT) * _dot(aim, _SIGHT) < 0.0  # type: ignore[arg-type]
                    ev.depth_turns.append(1.0 if wrong else 0.0)
                first = False
                if owns_all and d0 > LARGE_M:
                    e = (
                        G_RATE * acc[0] - aim[0],
                        G_RATE * acc[1] - aim[1],
                        G_RATE * acc[2] - aim[2],
                    )
                    ev.along.append(_dot(e, _SIGHT) / d0)
                    ev.across_1.append(_dot(e, _ACROSS_1) / d0)
                    ev.across_2.append(_dot(e, _ACROSS_2) / d0)
                onset, last_end = None, s.t
        if s.gripper and not prev.gripper:
            ev.grip_dist.append(math.dist(s.tip, goal(False)))
            if owns_all:
                g = goal(False)
                err = (s.tip[0] - g[0], s.tip[1] - g[1], s.tip[2] - g[2])
                along = _dot(err, _SIGHT)
                ev.end_along.append(along)
                ev.end_across.append(math.sqrt(max(_dot(err, err) - along * along, 0.0)))
            if last_end is not None:
                ev.grip_latency.append(s.t - last_end)
            on_at, moved = s.t, False
        if s.grasped and not prev.grasped:
            if on_at is not None and not moved:
                ev.grip_checks.append(s.t - on_at)
            last_end, searching, first = None, s.t, True
        if not s.gripper and prev.gripper:
            off_at = s.t
        if not s.grasped and prev.grasped:
            if off_at is not None:
                ev.release_checks.append(s.t - off_at)
            item += 1
            last_end, first = None, True
            searching = s.t if item < len(scene.items) else None
        prev = s
    if owns_all and ev.bumps:  # a trial never driven shows no person waiting
        ev.settled_off.append(settled)
    return ev


# ----------------------------------------------------------------------------------------------
# Statistics: one per fitted parameter

# the fields the statistics can estimate, in this order; the others are held at the base
FITTED: tuple[str, ...] = (
    "fitts_a",
    "fitts_b",
    "device_max",
    "reaction_s",
    "hesitation_s",
    "search_s",
    "grasp_check_s",
    "depth_compression",
    "arrival_dwell_s",
    "depth_reversal",
    "primary_gain",
)

# the fields :func:`statistics` has a statistic for but the fit holds by default: in the
# recovery measurement (docs/operators.md) the simulated statistics matched the recorded ones
# with other values of these than the truth, so the data do not pin them down
TRIED: tuple[str, ...] = ("sd_per_m", "endpoint_sd")

# fields whose value can be 0 (a built-in holds them there) are searched as log(value +
# shift), so that 0 is a value the fit can take and report; the others as log(value). The
# statistics of the same name get the same treatment where they can be 0 (a share)
SHIFT: dict[str, float] = {
    "depth_compression": 0.05,
    "arrival_dwell_s": 0.2,
    "depth_reversal": 0.05,
}
STAT_SHIFT: dict[str, float] = {"depth_reversal": 0.05}

# why the data cannot fix each of the other fields (printed with the fit)
HELD: dict[str, str] = {
    "reaction_spread": "the spread of the latencies mixes reaction, hesitation and waiting for "
    "the tip to settle; a few trials cannot tell them apart",
    "fitts_width_m": "enters only as amplitude/width inside Fitts' log: confounded with "
    "fitts_a and fitts_b",
    "lateral_sd_m": "the errors left at the goal are cut off by the correction loop at "
    "accept_m; only the distance-scaled part (sd_per_m) shows",
    "depth_sd_m": "as lateral_sd_m, along the line of sight",
    "sd_per_m": "a few large moves per trial: its error spread is too noisy to recover it "
    "(measured, docs/operators.md)",
    "endpoint_sd": "as sd_per_m, across the line of sight",
    "accept_m": "the last correction lands well inside it (it aims at the goal); it sets how "
    "many corrections are made, which a few trials barely show",
    "settle_speed": "the tip has slowed well below it by the time the gripper closes",
    "premature_release": "two releases per trial: too few to estimate a probability",
    "hand_stiffness": "shows only under haptic guidance, through forces the samples do not "
    "separate from intended travel",
    "rate_gain": "the console's rate gain and the operator's belief are not separable from "
    "the amplitude noise in a few trials",
}
FIELD_ORDER = tuple(f.name for f in dataclasses.fields(OperatorProfile))
_MIN = {"bumps": 3, "gaps": 2, "noise": 2}  # events a statistic needs


def statistics(events: Sequence[TrialEvents], *, base: OperatorProfile) -> dict[str, float]:
    """One statistic per parameter of :data:`FITTED` and :data:`TRIED` the events show.

    Each is led by the parameter it is named after (Fitts' regression over the submovements
    not stretched by the device's travel for ``fitts_a`` and ``fitts_b``, the peak travel of
    the stretched ones for ``device_max``, mean latencies, error spreads); the fit's
    Jacobian sorts out how the others move it. ``base`` gives Fitts' width. Missing events
    leave a parameter out.
    """
    pool = TrialEvents()
    for ev in events:
        for f in dataclasses.fields(TrialEvents):
            getattr(pool, f.name).extend(getattr(ev, f.name))
    out: dict[str, float] = {}
    b = pool.bumps
    if len(b) >= _MIN["bumps"]:
        top = max(x.peak for x in b)
        tops = [x.peak for x in b if x.peak >= 0.8 * top]  # moves stretched to the travel
        out["device_max"] = stats.median(tops)
        fitts = [x for x in b if x.peak < 0.75 * out["device_max"]]
        if len(fitts) >= _MIN["bumps"]:
            xs = [math.log2(1.0 + x.amp_dev * G_RATE / base.fitts_width_m) for x in fitts]
            ys = [x.end - x.onset for x in fitts]
            mx, my = stats.fmean(xs), stats.fmean(ys)
            sxx = sum((x - mx) ** 2 for x in xs)
            if sxx > 1e-9:
                slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
                out["fitts_b"] = slope
                out["fitts_a"] = my - slope * mx
    # the latencies, each led by one timing field (the fit's Jacobian sorts out the rest;
    # docs/operators.md, "The timing fields"): a pause between submovements is a reaction
    # plus an exponential hesitation, so the pauses' spread is the hesitation's and their
    # mean one reaction more; the button checks (gripper on -> grasped on, off -> off) are
    # the grasp check (plus a reaction, or the cube's settling); the time to start toward a
    # new goal a reaction and a search
    checks = [*pool.grip_checks, *pool.release_checks]
    if checks:
        out["grasp_check_s"] = stats.fmean(checks)
    if len(pool.gaps) >= _MIN["gaps"]:
        out["reaction_s"] = stats.fmean(pool.gaps)
        out["hesitation_s"] = stats.pstdev(pool.gaps)
    if pool.searches:
        out["search_s"] = stats.fmean(pool.searches)
    # the spread of large moves' errors: along the sight led by sd_per_m (x 3 there),
    # across it by the motor noise
    if len(pool.along) >= _MIN["noise"]:
        out["sd_per_m"] = math.sqrt(stats.pvariance(pool.along))
        across2 = (stats.pvariance(pool.across_1) + stats.pvariance(pool.across_2)) / 2.0
        out["endpoint_sd"] = math.sqrt(across2)
    # the depth impairment, each led by its field: depth against lateral error where the
    # gripper closes (a persistent depth bias leaves the tip off along the sight), the time
    # held still near the goal, the share of corrections that went the wrong way in depth,
    # and how far the first submovement toward a goal went
    if len(pool.end_along) >= _MIN["noise"]:
        depth = math.sqrt(stats.fmean(x * x for x in pool.end_along))
        lateral = math.sqrt(stats.fmean(x * x for x in pool.end_across))
        if lateral > 0.0:
            out["depth_compression"] = depth / lateral
    if pool.settled_off:
        out["arrival_dwell_s"] = stats.fmean(pool.settled_off)
    if len(pool.depth_turns) >= _MIN["noise"]:
        out["depth_reversal"] = stats.fmean(pool.depth_turns)
    if len(pool.primary) >= _MIN["noise"]:
        out["primary_gain"] = stats.fmean(pool.primary)
    return out


# ----------------------------------------------------------------------------------------------
# The fit


@dataclass(frozen=True, slots=True)
class Estimate:
    """A fitted parameter: the value, its standard error and a 95 % interval."""

    value: float
    se: float
    low: float
    high: float


@dataclass(frozen=True, slots=True)
class FitResult:
    """What ``sgm operator fit`` reports; ``profile`` is the fitted profile itself."""

    profile: OperatorProfile
    base: OperatorProfile
    estimates: dict[str, Estimate]
    held: dict[str, str]  # field -> why it is held at the base value
    observed: dict[str, float]
    simulated: dict[str, float]
    distance: float  # standardized distance at the estimate (about len(estimates) if it fits)
    trials: list[str]
    simulations: int  # simulated trials in all
    iterations: int
    # pairs of fitted fields whose estimates correlate beyond CONFOUNDED_R (field, field, r):
    # the twins cannot tell them apart, only their combination
    confounded: list[tuple[str, str, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        return {
            "profile": {
                f.name: getattr(self.profile, f.name) for f in dataclasses.fields(self.profile)
            },
            "base": self.base.name,
            "estimates": {k: dataclasses.asdict(v) for k, v in self.estimates.items()},
            "held": {
                k: {"value": getattr(self.profile, k), "why": w} for k, w in self.held.items()
            },
            "observed": self.observed,
            "simulated": self.simulated,
            "distance": self.distance,
            "trials": self.trials,
            "simulations": self.simulations,
            "iterations": self.iterations,
            "confounded": [{"fields": [a, b], "r": r} for a, b, r in self.confounded],
            "not_identified": self.not_identified,
            "shortfall": self.shortfall(),
        }

    @property
    def not_identified(self) -> list[str]:
        """The fitted fields these trials did not pin down (held at the base)."""
        return [k for k, why in self.held.items() if why.startswith("not identified")]

    def shortfall(self) -> str | None:
        """One line when some fitted field is not identified: how many, from how many trials,
        and where the guidance on the number of trials to record is."""
        missing = self.not_identified
        if not missing:
            return None
        return (
            f"{len(missing)} of {len(missing) + len(self.estimates)} fields not identified "
            f"from {len(self.trials)} trial(s); docs/operators.md 'How many trials' says how "
            "many to record"
        )


Simulator = Callable[[OperatorProfile, Recording, int], Sequence[Sample]]


def simulate_twin(profile: OperatorProfile, rec: Recording, seed: int) -> Sequence[Sample]:
    """A simulated trial like ``rec``: the same scene, paradigm and rate, seeded."""
    # a candidate that never finishes costs at most twice the recording (plus a minute)
    longest = 60.0 + 2.0 * (rec.samples[-1].t - rec.samples[0].t)
    result = run_trial(
        rec.paradigm,
        operator=profile,
        seed=seed,
        rate_hz=rec.rate_hz,
        max_time_s=longest,
        config=ControlConfig(scene=rec.scene),
        port=rec.port,
    )
    return result.samples


def _with(base: OperatorProfile, values: Mapping[str, float], name: str) -> OperatorProfile:
    return dataclasses.replace(base, name=name, **values)


def _left_out(events: Sequence[TrialEvents], base: OperatorProfile) -> list[dict[str, float]]:
    """The statistics with each trial left out in turn (a statistic a left-out set lacks
    keeps the full set's value)."""
    full = statistics(events, base=base)
    out = []
    for i in range(len(events)):
        s = statistics([e for j, e in enumerate(events) if j != i], base=base)
        out.append({k: s.get(k, v) for k, v in full.items()})
    return out


def _jackknife_sd(xs: Sequence[float]) -> float:
    n = len(xs)
    m = stats.fmean(xs)
    return math.sqrt((n - 1) / n * sum((x - m) ** 2 for x in xs))


def _spread(left_out: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Each statistic's jackknife standard error from its left-out values (none under 3)."""
    if len(left_out) < 3:
        return {}
    return {k: _jackknife_sd([r[k] for r in left_out]) for k in left_out[0]}


def _jackknife(events: Sequence[TrialEvents], base: OperatorProfile) -> dict[str, float]:
    """Standard error of each statistic over the given trials (leave one trial out)."""
    return _spread(_left_out(events, base)) if len(events) >= 3 else {}


_FLOOR = 0.05  # x the base value: a statistic below it (a difference can be < 0) counts as it
# the difference step in log-parameter (a factor of 2; each way at the curvature): trials
# diverge with any change of a parameter, common random numbers or not, so a smaller step
# measures the draws' noise more than the parameter's effect (measured, docs/operators.md)
STEP = 0.7
# a field whose term of J' W J is under this many times the twins' own noise in it is held:
# pure noise gives about 1 (a chi-square over the statistics, divided by their number)
NOISE_RATIO = 4.0
CONFOUNDED_R = 0.9  # |correlation| of two estimates above which the twins cannot tell them apart
# twins in all, by default: the Jacobian's differences are as noisy as the twins they
# average, whatever the number of recorded trials, so a few recorded trials get more twins each
# (2 per trial from 10 trials on; measured, docs/operators.md "How many trials")
MIN_TWINS = 20


def _information(
    jac: np.ndarray, w: np.ndarray, left: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """J' W J, and the part of it the twins' noise in J adds: from ``left`` (J with each twin
    left out in turn, twins x statistics x fields), the jackknife covariance of J's columns
    per statistic, weighted by W. None: no twins' spread known, no share."""
    information = jac.T @ (w[:, None] * jac)
    if left is None or len(left) < 3:
        return information, np.zeros_like(information)
    n = len(left)
    dev = left - left.mean(axis=0)
    return information, (n - 1) / n * np.einsum("r,tri,trj->ij", w, dev, dev)


def _covariance(information: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The estimates' covariance from J' W J and the twins' noise N in it, and which fields
    the noise makes up most of (their term under :data:`NOISE_RATIO` x N's). Those get no
    bound and stay out of the others' covariance (left in, a column of noise lends the others
    its false information); each other field's variance is scaled up by its own term over
    that term less its noise (at most 4 / 3), so that its interval is not the noise's. N's
    off-diagonal terms are not taken out: the matrix less a noisy N can lose its
    positiveness in a direction several fields share, which would hold them all."""
    p = len(information)
    own, term = np.diag(noise), np.diag(information)
    noisy = (term <= 0.0) | (term < NOISE_RATIO * own)  # no effect at all, or mostly noise
    cov = np.full((p, p), np.inf)
    keep = np.flatnonzero(~noisy)
    if keep.size and np.isfinite(information).all():
        try:
            sub = np.linalg.inv(information[np.ix_(keep, keep)])
        except np.linalg.LinAlgError:
            return cov, noisy
        scale = np.sqrt(term[keep] / (term[keep] - own[keep]))
        cov[np.ix_(keep, keep)] = sub * np.outer(scale, scale)
    return cov, noisy


def twins_per_trial(n_trials: int, reps: int | None = None) -> int:
    """``reps`` if given, else 2 per recorded trial and at least :data:`MIN_TWINS` in all."""
    if reps is not None:
        return reps
    return max(2, math.ceil(MIN_TWINS / max(n_trials, 1)))


@dataclass(frozen=True, slots=True)
class _Axis:
    """One fitted field's search coordinate: u = log(value + shift), within [lo, hi]."""

    shift: float
    u0: float  # the base's value
    lo: float
    hi: float
    step: float  # the difference step in u

    def value(self, u: float) -> float:
        v = math.exp(u) - self.shift
        return v if v > 1e-12 else 0.0  # at the lower bound exactly 0, not a rounding


def _axis(name: str, base: OperatorProfile) -> _Axis:
    doc = FIELDS[name]
    shift = SHIFT.get(name, 0.0)
    u0 = (
        math.log(getattr(base, name) + shift) if shift else math.log(max(getattr(base, name), 1e-6))
    )
    # within a factor of 10 of the base (20 on a shifted field), and the field's valid range
    lo = math.log(doc.low + shift) if shift else u0 - 2.3
    hi = u0 + (3.0 if shift else 2.3)
    if math.isfinite(doc.high):
        hi = min(hi, math.log(doc.high + shift))
    return _Axis(shift=shift, u0=u0, lo=lo, hi=hi, step=STEP)


def fit(
    recordings: Sequence[Recording],
    *,
    base: OperatorProfile,
    name: str = "fitted",
    reps: int | None = None,
    iterations: int = 6,
    seed: int = 0,
    fields: Sequence[str] = (),
    simulate: Simulator = simulate_twin,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit the :data:`FITTED` parameters to ``recordings``, the others held at ``base``.

    Every candidate is judged on ``reps`` simulated twins of each recording (None: 2, and at
    least :data:`MIN_TWINS` in all, :func:`twins_per_trial`), always with
    the same seeds (common random numbers: the statistics then change with the parameters,
    not with the draws). In log space (log(value + shift) for a field that can be 0), the
    statistics' Jacobian is taken by forward differences at the base, and Gauss-Newton
    steps (Broyden-updated) minimise the standardized distance between recorded and
    simulated statistics; the candidate of least distance is the estimate. Its covariance is
    the inverse curvature of that distance at the estimate, (J' W J)^-1: J by central
    differences there, W from the jackknife variance of the statistics (over the simulated
    trials scaled to the recorded ones, or over the recorded ones, the larger) plus the
    simulation's share. N, the part of J' W J that the twins' own noise in J adds (a noisy J
    looks informative), is measured by leaving each twin out: a field whose term is mostly N
    is held and left out of the others' covariance, and each other field's variance is
    scaled by its term over its term less N (:func:`_covariance`). A parameter whose standard
    error exceeds a factor of e is held at the base and reported so; two
    whose estimates correlate beyond :data:`CONFOUNDED_R` are reported as not told apart
    (``confounded``).
    """
    if not recordings:
        raise FitError("no recorded trials to fit; give --trial ID, --session ID or --samples")
    reps = twins_per_trial(len(recordings), reps)
    if reps < 1 or iterations < 0:
        raise ValueError("reps must be at least 1, iterations at least 0")
    observed_events = [trial_events(r.samples, r.scene) for r in recordings]
    observed = statistics(observed_events, base=base)
    chosen = tuple(fields) or FITTED
    keys = [k for k in chosen if k in observed]
    if not keys:
        raise FitError(
            "the trials show no submovements or button presses to fit; give trials in which "
            "the operator drove the robot"
        )
    held = dict(HELD)
    for k in chosen:
        if k not in observed:
            held[k] = "no events in these trials estimate it (e.g. no axis was the operator's)"
    axes = [_axis(k, base) for k in keys]
    # a statistic's log: log(s + shift) for a share, else log(s) with s floored (a
    # difference can be < 0)
    sshift = {k: STAT_SHIFT.get(k, 0.0) for k in keys}
    floor = {k: max(getattr(base, k), 1e-6) * _FLOOR for k in keys}

    def slog(k: str, v: float) -> float:
        return math.log(max(v, 0.0) + sshift[k]) if sshift[k] else math.log(max(v, floor[k]))

    def sscale(k: str, v: float) -> float:  # d s / d log-statistic at s
        return max(v, 0.0) + sshift[k] if sshift[k] else max(abs(v), floor[k])

    n_obs, n_sim = len(recordings), len(recordings) * reps
    p = len(keys)

    def logs(values: Mapping[str, float]) -> np.ndarray:
        return np.array([slog(k, values.get(k, 0.0)) for k in keys])

    target = logs(observed)
    obs_se = _jackknife(observed_events, base)
    runs = 0

    def candidate(u: np.ndarray) -> OperatorProfile:
        values = {k: a.value(float(v)) for k, a, v in zip(keys, axes, u, strict=True)}
        return _with(base, values, name)

    def evaluate(
        u: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float], list[dict[str, float]]]:
        """The twins' log statistics at ``u``, their standard errors, the statistics and the
        statistics with each twin left out (the jackknife's, kept for the curvature)."""
        nonlocal runs
        cand = candidate(u)
        sims = [
            trial_events(simulate(cand, rec, seed + 7919 * j + r), rec.scene)
            for j, rec in enumerate(recordings)
            for r in range(reps)
        ]
        runs += len(sims)
        sim = statistics(sims, base=base)
        dropped = _left_out(sims, base) if len(sims) >= 3 else []
        jack = _spread(dropped)
        # a statistic's log standard error for the recorded trials (the larger of the
        # simulated trials' scaled to their number and the recorded trials' own), with the
        # simulation's own noise on top. Neither known (fewer than 3 trials both ways: no
        # jackknife), the spread is unknown: infinite, never the 2 % floor, which would make
        # the intervals of one recorded trial falsely tight
        se = np.array(
            [
                max(
                    jack[k] / sscale(k, sim.get(k, 0.0)) * math.sqrt(n_sim / n_obs)
                    if k in jack
                    else 0.0,
                    obs_se[k] / sscale(k, observed[k]) if k in obs_se else 0.0,
                    0.02,
                )
                * math.sqrt(1.0 + n_obs / n_sim)
                if k in jack or k in obs_se
                else math.inf
                for k in keys
            ]
        )
        return logs(sim), se, sim, dropped

    def jacobian(u: np.ndarray, s: np.ndarray, label: str) -> np.ndarray:
        jac = np.zeros((p, p))
        for i, a in enumerate(axes):
            h = a.step if u[i] + a.step <= a.hi else -a.step  # backward at the upper bound
            du = np.zeros(p)
            du[i] = h
            si = evaluate(u + du)[0]
            jac[:, i] = (si - s) / h
            if progress is not None:
                progress(f"{label} {i + 1}/{p} ({keys[i]})")
        return jac

    def curvature(
        u: np.ndarray, centre: tuple[np.ndarray, list[dict[str, float]]]
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The Jacobian by central differences on the same twins' seeds, and each entry with
        each twin left out in turn (twins x statistics x fields; None: under 3 twins), from
        which the twins' noise in it follows. A forward difference would share one noisy
        centre among all columns and make unrelated fields look confounded."""
        jac = np.zeros((p, p))
        left = np.zeros((n_sim, p, p)) if n_sim >= 3 else None
        for i, a in enumerate(axes):
            up, down = min(a.step, float(hi[i] - u[i])), min(a.step, float(u[i] - lo[i]))
            ends = []
            for h in (up, -down):
                if h != 0.0:
                    du = np.zeros(p)
                    du[i] = h
                    s_h, _, _, dropped = evaluate(u + du)
                    ends.append((s_h, dropped))
                else:  # at a bound: the centre itself (a one-sided difference)
                    ends.append(centre)
            (s_up, left_up), (s_down, left_down) = ends
            width = up + down
            jac[:, i] = (s_up - s_down) / width
            if left is not None:
                for t, (x, y) in enumerate(zip(left_up, left_down, strict=True)):
                    left[t, :, i] = (logs(x) - logs(y)) / width
            if progress is not None:
                progress(f"curvature {i + 1}/{p} ({keys[i]})")
        return jac, left

    lo = np.array([a.lo for a in axes])
    hi = np.array([a.hi for a in axes])
    u0 = np.clip(np.array([a.u0 for a in axes]), lo, hi)
    s0, se0, sim0, left0 = evaluate(u0)
    jac = jacobian(u0, s0, "slope")

    def dist(s: np.ndarray, se: np.ndarray) -> float:
        return float(np.sum(((target - s) / se) ** 2))

    tried = [(dist(s0, se0), u0, s0, se0, sim0, left0)]
    # Levenberg-Marquardt: a step that does not lower the distance is not taken (the damping
    # grows and the next step is shorter); the Jacobian learns from every step (Broyden)
    u, s_cur, se_cur, d_cur, damping = u0, s0, se0, tried[0][0], 0.01
    for it in range(iterations):
        w = 1.0 / se_cur**2
        jwj = jac.T @ (w[:, None] * jac)
        a = jwj + damping * np.diag(np.diag(jwj)) + 1e-6 * np.eye(p)
        step = np.linalg.solve(a, jac.T @ (w * (target - s_cur)))
        step = np.clip(step, -0.5, 0.5)
        u_new = np.clip(u + step, lo, hi)
        s_new, se_new, sim_new, left_new = evaluate(u_new)
        d = u_new - u
        if float(d @ d) > 1e-12:  # Broyden's update: the secant along the step
            jac = jac + np.outer((s_new - s_cur) - jac @ d, d) / float(d @ d)
        d_new = dist(s_new, se_new)
        tried.append((d_new, u_new, s_new, se_new, sim_new, left_new))
        if d_new < d_cur:
            u, s_cur, se_cur, d_cur, damping = u_new, s_new, se_new, d_new, damping / 3.0
        else:
            damping *= 4.0
        if progress is not None:
            progress(f"iteration {it + 1}/{iterations}: distance {d_new:.2f}")
    best_d, best_u, best_s, best_se, best_sim, best_left = min(tried, key=lambda x: x[0])
    w = 1.0 / best_se**2
    left = None
    if iterations > 0:  # the curvature at the estimate, not the base's secant
        jac, left = curvature(best_u, (best_s, best_left))
    information, noise = _information(jac, w, left)
    cov, noisy = _covariance(information, noise)
    estimates = {}
    sds = [
        math.sqrt(max(float(cov[i, i]), 0.0)) if np.isfinite(cov[i, i]) else math.inf
        for i in range(p)
    ]
    spread_unknown = not np.isfinite(best_se).any()
    for i, (k, a) in enumerate(zip(keys, axes, strict=True)):
        sd = sds[i]
        if spread_unknown:
            held[k] = (
                f"not identified by these trials ({n_obs} trial(s) and {n_sim} twin(s) cannot "
                "show the statistics' spread: the jackknife needs 3)"
            )
            continue
        if noisy[i] and noise[i, i] > 0.0:
            held[k] = (
                "not identified: the twins' own noise makes up most of its effect on the "
                f"statistics ({information[i, i] / noise[i, i]:.2g} x that noise alone; more "
                "twins, --reps, or more trials)"
            )
            continue
        if noisy[i]:
            held[k] = "not identified: it does not move the statistics of these trials"
            continue
        if not sd <= 1.0:
            held[k] = f"not identified by these trials (log standard error {sd:.2g} > 1)"
            continue
        ui = float(best_u[i])
        v = a.value(ui)
        estimates[k] = Estimate(
            v,
            (v + a.shift) * sd,
            a.value(ui - 1.96 * sd),
            min(a.value(ui + 1.96 * sd), FIELDS[k].high),
        )
    confounded = []
    for i, j in itertools.combinations(range(p), 2):
        if keys[i] in estimates and keys[j] in estimates and sds[i] > 0 and sds[j] > 0:
            r = float(cov[i, j]) / (sds[i] * sds[j])
            if abs(r) > CONFOUNDED_R:
                confounded.append((keys[i], keys[j], round(r, 3)))
    profile = _with(base, {k: e.value for k, e in estimates.items()}, name)
    return FitResult(
        profile=profile,
        base=base,
        estimates=estimates,
        held={k: held[k] for k in FIELD_ORDER if k in held and k not in estimates},
        observed={k: observed[k] for k in keys},
        simulated={k: best_sim[k] for k in keys if k in best_sim},
        distance=best_d,
        trials=[r.label for r in recordings],
        simulations=runs,
        iterations=iterations,
        confounded=confounded,
    )


# ----------------------------------------------------------------------------------------------
# Loading recorded trials


def read_samples_csv(path: Path, *, scene: Scene, port: PortSpec | None = None) -> Recording:
    """A recording from an exported ``samples.csv`` (``sgm simulate --samples``, the session
    zip's ``trials/*.csv``); a missing column is named with what to do."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FitError(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    rows = csv.reader(io.StringIO(text))
    header = next(rows, None)
    if not header:
        raise FitError(f"{path}: empty file; give a samples CSV exported by sgm")
    n_items = sum(1 for c in header if re.fullmatch(r"item\d+_x", c))
    want = SCHEMA.columns(n_items)
    missing = [c for c in want if c not in header]
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise FitError(
            f"{path}: missing column(s) {', '.join(missing[:3])}{more}; give a samples CSV "
            "as sgm exports it (sgm simulate --samples, or the session export's trials/*.csv)"
        )
    if header != want:
        raise FitError(f"{path}: the columns are not in sgm's order; export the trial again")
    try:
        samples = [SCHEMA.from_csv_row(r, n_items) for r in rows]
    except (ValueError, TypeError) as exc:
        raise FitError(f"{path}: a row cannot be read ({exc}); export the trial again") from None
    return recording(str(path), samples, scene=scene, port=port)


def read_database(
    url: str, *, trials: Sequence[int] = (), session: int | None = None
) -> list[Recording]:
    """Recordings from the study database: the given trials, or a session's trials that
    have samples. Each trial's scene is the one it stored at its start."""
    from sqlalchemy import select

    from app.lab.db import (
        EventRow,
        StudySession,
        Trial,
        load_samples,
        make_engine,
        session_factory,
        sqlite_file,
    )

    db = sqlite_file(url)
    if db is not None and not db.exists():  # opening it would make an empty one
        raise FitError(f"no database at {db}; set SGM_DATABASE_URL to the console's database")
    try:
        factory = session_factory(make_engine(url))
    except Exception as exc:  # any driver error: a bad URL or server
        raise FitError(f"cannot open the database {url}: {exc}") from None
    out: list[Recording] = []
    with factory() as s:
        if session is not None:
            ss = s.get(StudySession, session)
            if ss is None:
                raise FitError(f"no session {session} in {url}; list them on the experimenter page")
            rows = list(s.scalars(select(Trial).where(Trial.session_id == session)))
        else:
            rows = []
            for tid in trials:
                t = s.get(Trial, tid)
                if t is None:
                    raise FitError(f"no trial {tid} in {url}; check the id (summary.csv, trial_id)")
                rows.append(t)
        for t in rows:
            samples = load_samples(s, t.id)
            if not samples and session is not None:
                continue  # a session's trial not run (yet)
            scene = Scene.model_validate_json(t.scene) if t.scene else Scene()
            # a bridge reports its device's link once a second: the hand held a device
            bridged = s.scalar(
                select(EventRow.id)
                .where(EventRow.trial_id == t.id, EventRow.kind == "device_link")
                .limit(1)
            )
            port = PortSpec() if bridged is not None else None
            out.append(recording(f"trial {t.id}", samples, scene=scene, port=port))
    if not out:
        raise FitError(f"session {session} has no recorded trials yet; run some first")
    return out
