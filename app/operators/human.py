"""A model of a person at a haptic device, in rate mode (the paper's simulated setup).

What it captures, and why each matters to the paradigms:

* Perception with depth error: the goal and the tip are seen in a perspective view with no
  stereo, so errors along the line of sight are several times the lateral ones, and shrink as
  the tip nears the goal (relative cues). Steering (x, y) suffers most: the view looks along y.
* Reaction times and hesitations between actions (lognormal), longer for naive operators, and
  a visual search each time a new goal has to be found in the view: the pauses far from the
  goal in which assist-as-needed is meant to help.
* Minimum-jerk submovements whose duration follows Fitts' law, with endpoint noise, repeated as
  corrective submovements until the tip looks close enough.
* A compliant hand: the guidance force displaces the device by f / k_hand, so haptic assistance
  really moves the command.
* Buttons with human timing: the gripper after the tip looks settled (or, sometimes, while it is
  still moving: a premature release, less often when the paradigm leaves the operator fewer axes
  to drive and so more attention for the button), the grasp indication after seeing the cube
  come along.

The model owns only the axes the paradigm leaves to it, and its randomness is one seeded stream.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Literal

from app.core.messages import OperatorCommand, OperatorView
from app.core.scene import Scene
from app.core.vectors import Vec3

Stage = Literal["reach", "grip", "confirm", "carry", "release", "unconfirm", "done"]


@dataclass(frozen=True, slots=True, kw_only=True)
class OperatorProfile:
    name: str
    reaction_s: float  # median reaction time
    reaction_spread: float  # lognormal sigma
    hesitation_s: float  # mean extra pause before a new submovement
    search_s: float  # median time to find a new goal in the 3D view (lognormal, sigma 0.4)
    fitts_a: float  # s
    fitts_b: float  # s per bit
    fitts_width_m: float  # effective target width
    lateral_sd_m: float  # perception noise across the line of sight, at the goal
    depth_sd_m: float  # along the line of sight, at the goal
    sd_per_m: float  # extra perception sd per metre of tip-goal distance (x depth factor)
    endpoint_sd: float  # motor noise, fraction of the submovement amplitude
    accept_m: float  # looks close enough to act
    settle_speed: float  # m/s: looks still
    premature_release: float  # probability of releasing while the tip still moves
    hand_stiffness: float  # N/m of the arm holding the device
    grasp_check_s: float  # time to see whether the cube came along
    rate_gain: float = 2.0  # m/s per m of device travel it believes in
    device_max: float = 0.05  # m of device travel


PROFILES: dict[str, OperatorProfile] = {
    "expert": OperatorProfile(
        name="expert",
        reaction_s=0.25,
        reaction_spread=0.25,
        hesitation_s=0.1,
        search_s=0.3,
        fitts_a=0.35,
        fitts_b=0.25,
        fitts_width_m=0.02,
        lateral_sd_m=0.002,
        depth_sd_m=0.006,
        sd_per_m=0.04,
        endpoint_sd=0.05,
        accept_m=0.008,
        settle_speed=0.01,
        premature_release=0.1,
        hand_stiffness=250.0,
        grasp_check_s=0.3,
    ),
    "naive": OperatorProfile(
        name="naive",
        reaction_s=0.45,
        reaction_spread=0.35,
        hesitation_s=0.9,
        search_s=1.6,
        fitts_a=0.5,
        fitts_b=0.45,
        fitts_width_m=0.02,
        lateral_sd_m=0.004,
        depth_sd_m=0.016,
        sd_per_m=0.12,
        endpoint_sd=0.12,
        accept_m=0.014,
        settle_speed=0.02,
        premature_release=0.35,
        hand_stiffness=120.0,
        grasp_check_s=0.5,
    ),
}

# The operator's line of sight in the base frame (from in front of the workspace, a little
# above it): depth errors lie mostly along y, partly along z.
_SIGHT = (0.0, 0.97, 0.243)


@dataclass(slots=True)
class _Move:
    start: float
    duration: float
    delta: Vec3


class SimulatedOperator:
    """An expert or naive operator (a :class:`~app.core.interfaces.Teleoperator`);
    ``reset(seed=...)`` makes it deterministic."""

    def __init__(self, profile: OperatorProfile, *, scene: Scene | None = None) -> None:
        self.profile = profile
        self.scene = scene or Scene()
        self.rng = random.Random(0)
        self.stage: Stage = "reach"
        self.item = 0
        self.move: _Move | None = None
        self.busy_until = 0.0
        self.gripper = self.grasped = self.premature = False
        self.last_tip: Vec3 = self.scene.start_tip

    def reset(self, *, seed: int | None = None, scene: Scene | None = None) -> None:
        if scene is not None:
            self.scene = scene
        self.rng = random.Random(seed)
        self.stage, self.item, self.move = "reach", 0, None
        self.busy_until = self._search(self._reaction(0.0))  # finds the first cube
        self.gripper = self.grasped = self.premature = False
        self.last_tip = self.scene.start_tip

    # -- perception and timing ---------------------------------------------------------
    def _reaction(self, t: float) -> float:
        p = self.profile
        return t + p.reaction_s * math.exp(self.rng.gauss(0.0, p.reaction_spread))

    def _search(self, t: float) -> float:
        """When a new goal has been found in the view (no stereo: slow for a novice)."""
        return t + self.profile.search_s * math.exp(self.rng.gauss(0.0, 0.4))

    def _perceive(self, point: Vec3, tip: Vec3) -> Vec3:
        """``point`` as seen: lateral and (larger) line-of-sight error, growing with distance."""
        p = self.profile
        dist = math.dist(point, tip)
        lat = p.lateral_sd_m + p.sd_per_m * dist
        dep = p.depth_sd_m + 3.0 * p.sd_per_m * dist
        e = [self.rng.gauss(0.0, lat) for _ in range(3)]
        along = e[0] * _SIGHT[0] + e[1] * _SIGHT[1] + e[2] * _SIGHT[2]
        extra = self.rng.gauss(0.0, dep)
        return tuple(point[i] + e[i] - along * _SIGHT[i] + extra * _SIGHT[i] for i in range(3))  # type: ignore[return-value]

    def _goal(self) -> Vec3:
        if self.stage in ("reach", "grip", "confirm"):
            return self.scene.item_grasp_point(self.item)
        return self.scene.target_place_point(self.item)

    def _plan(self, t: float, tip: Vec3, controls: tuple[bool, bool, bool]) -> None:
        """A new (corrective) submovement toward the perceived goal, on the owned axes."""
        p = self.profile
        seen = self._perceive(self._goal(), tip)
        delta = [(seen[i] - tip[i]) if controls[i] else 0.0 for i in range(3)]
        amp = math.sqrt(sum(d * d for d in delta))
        if amp < 1e-4:
            self.move = None
            return
        noise = p.endpoint_sd * amp
        delta = [
            d + self.rng.gauss(0.0, noise) if controls[i] else 0.0 for i, d in enumerate(delta)
        ]
        duration = p.fitts_a + p.fitts_b * math.log2(1.0 + amp / p.fitts_width_m)
        # the device travel limits the speed: stretch the move so its peak fits
        peak = 1.875 * amp / duration
        duration = max(duration, 1.875 * amp / (p.rate_gain * p.device_max))
        del peak
        self.move = _Move(t, duration, (delta[0], delta[1], delta[2]))

    # -- the policy ----------------------------------------------------------------------
    def act(self, view: OperatorView, dt: float) -> OperatorCommand:
        p = self.profile
        t, tip = view.t, view.tip
        speed = math.dist(tip, self.last_tip) / dt if dt > 0 else 0.0
        self.last_tip = tip
        vel = [0.0, 0.0, 0.0]
        if self.move is not None:
            s = (t - self.move.start) / self.move.duration
            if s >= 1.0:
                self.move = None
                self.busy_until = self._reaction(t) + self.rng.expovariate(1.0 / p.hesitation_s)
            elif s >= 0.0:
                shape = 30.0 * s * s * (1.0 - s) * (1.0 - s) / self.move.duration
                vel = [d * shape for d in self.move.delta]
        if self.move is None and t >= self.busy_until:
            self._decide(view, speed)
        # hand: device travel for the intended velocity, plus the guidance pushing it
        k = p.hand_stiffness
        vec = tuple(
            max(-p.device_max, min(p.device_max, vel[i] / p.rate_gain + view.force_device[i] / k))
            for i in range(3)
        )
        return OperatorCommand(
            vector=(vec[0], vec[1], vec[2]),
            mode="rate",
            device="haptic",
            gripper=self.gripper,
            grasped=self.grasped,
        )

    def _decide(self, view: OperatorView, speed: float) -> None:
        """Between movements: act on what the scene looks like now."""
        p = self.profile
        t, tip = view.t, view.tip
        any_axis = any(view.controls)
        if self.stage == "done":
            return
        if self.stage in ("reach", "carry"):
            seen = self._perceive(self._goal(), tip)
            close = math.dist(seen, tip) <= p.accept_m
            still = speed <= p.settle_speed
            if self.stage == "carry" and not self.premature and close is False:
                near = math.dist(seen, tip) <= 2.5 * p.accept_m
                # fewer owned axes leave more attention for the release (workload)
                load = 0.5 + sum(view.controls) / 6.0
                rushed = self.rng.random() < p.premature_release * load
                if near and speed > p.settle_speed and rushed:
                    self.premature = True
                    close = still = True
            if close and still:
                self.stage = "grip" if self.stage == "reach" else "release"
                self.busy_until = self._reaction(t)
            elif any_axis and (still or math.dist(seen, tip) > 4 * p.accept_m):
                self._plan(t, tip, view.controls)
                if self.move is None:
                    self.busy_until = self._reaction(t)
            else:
                self.busy_until = t + 0.1  # watch the robot move
        elif self.stage == "grip":
            self.gripper = True
            self.stage = "confirm"
            self.busy_until = t + p.grasp_check_s + self._reaction(0.0)
        elif self.stage == "confirm":
            if view.holding == self.item:
                self.grasped = True
                self.stage, self.premature = "carry", False
                self.busy_until = self._search(self._reaction(t))
            else:  # the cube did not come along: look again and correct
                self.stage = "reach"
                self.busy_until = t
        elif self.stage == "release":
            self.gripper = False
            self.stage = "unconfirm"
            self.busy_until = t + p.grasp_check_s
        elif self.stage == "unconfirm":
            if view.holding is None:
                self.busy_until = self._reaction(t)
                self.grasped = False
                if self.item + 1 < len(self.scene.items):
                    self.item += 1
                    self.stage = "reach"
                    self.busy_until = self._search(self.busy_until)
                else:
                    self.stage = "done"
            else:
                self.busy_until = t + 0.1
