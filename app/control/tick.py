"""The control tick: one pure, deterministic function of (state, input, dt).

    input device -> c;  goal selection -> g;  d = blend(c, a(g));  guidance force f;
    inverse kinematics + closed loop (d, tip) -> motor commands.

The live server, headless runs and replay all call :func:`tick`; the robot backend (simulator or
hardware) is stepped with its motor command outside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from app.control import assistance as assist
from app.control import goals
from app.control.lowlevel import ControlGains, ControlState, control_step, hold_brake
from app.control.mapping import (
    DEFAULT_MAPPINGS,
    DeviceMapping,
    to_device_force,
    to_robot,
)
from app.control.paradigms import PRESETS, Paradigm, autonomy_step, blend, ramp
from app.core import num
from app.core.messages import Device, Mode, MotorCommand
from app.core.scene import Scene
from app.core.vectors import ZERO, Vec3

if TYPE_CHECKING:
    from app.core.messages import Observation, OperatorCommand

_NO_AAN = assist.AanState()
_NO_FIXED = assist.FixedState()


@dataclass(frozen=True, slots=True, kw_only=True)
class Workspace:
    """Where the operator's command may go (base frame, m)."""

    xy_max: float = 0.45
    z_min: float = 0.20
    z_max: float = 0.70


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlConfig:
    """Everything the tick needs besides its state; defaults are the paper's values."""

    scene: Scene = field(default_factory=Scene)
    gains: ControlGains = field(default_factory=ControlGains)
    aan: assist.AanParams = field(default_factory=assist.AanParams)
    fixed: assist.FixedParams = field(default_factory=assist.FixedParams)
    goal: goals.GoalParams = field(default_factory=goals.GoalParams)
    mappings: dict[Device, DeviceMapping] = field(default_factory=lambda: dict(DEFAULT_MAPPINGS))
    workspace: Workspace = field(default_factory=Workspace)
    auto_steer_speed: float = 0.10  # m/s of the autonomous command in x, y
    auto_evert_speed: float = 0.10  # m/s of the autonomous command in z
    alpha_rate: float = 2.0  # 1/s: a full paradigm switch blends over 0.5 s
    use_grasp_sensor: bool = False  # let the simulator's truth stand in for the grasp button
    velocity_tau_s: float = 0.05  # low-pass of the tip velocity (fixed assistance damping)
    hold_damping: float = 1.0  # in a hold only: reel m/s per m/s of measured growth (brakes)


@dataclass(frozen=True, slots=True)
class TickInput:
    """One operator command plus the latest measurements."""

    vector: Vec3 = ZERO  # device frame: position (position mode) or deflection (rate mode)
    mode: Mode = "rate"
    device: Device = "haptic"
    gripper: bool = False  # level: attract while true, inflate to release when false
    grasped: bool = False  # level: the operator asserts an item is held
    hold: bool = False  # watchdog: the robot holds still, inputs are ignored
    tip: Vec3 = ZERO  # measured tip
    pressure: float = 0.0
    holding_truth: int | None = None  # simulator's grasp sensor


def tick_input(
    command: OperatorCommand,
    obs: Observation,
    *,
    gripper: bool,
    grasped: bool,
    hold: bool = False,
) -> TickInput:
    """The tick's input from an operator command and the robot's latest observation."""
    return TickInput(
        vector=command.vector,
        mode=command.mode,
        device=command.device,
        gripper=gripper,
        grasped=grasped,
        hold=hold,
        tip=obs.tip,
        pressure=obs.pressure,
        holding_truth=obs.holding,
    )


@dataclass(frozen=True, slots=True)
class TickOutput:
    desired: Vec3
    goal: Vec3
    force: Vec3  # robot base frame, N
    force_device: Vec3  # device frame, saturated
    distance: float  # m = |g - tip|
    stiffness: float  # assist-as-needed k (N/m)
    phase: goals.Phase
    item: int  # one-based
    motor: MotorCommand
    psi: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ControllerState:
    paradigm: Paradigm
    alpha: Vec3  # effective weights, ramping toward paradigm.alpha
    auto: Vec3  # a
    cmd: Vec3  # c (robot frame)
    clutch: Vec3  # position-mode offset that keeps c continuous
    desired: Vec3  # d
    goal: goals.GoalState
    aan: assist.AanState
    fixed: assist.FixedState
    control: ControlState
    tip: Vec3
    velocity: Vec3
    mode: Mode
    t: float = 0.0
    tick: int = 0
    held: bool = False  # the last tick held: the point held is ``desired``


def initial(
    config: ControlConfig, *, tip: Vec3, paradigm: Paradigm | None = None
) -> ControllerState:
    """Start of a trial: d = c = a = the tip, first goal item 1."""
    par = paradigm or PRESETS["full-teleoperation"]
    return ControllerState(
        paradigm=par,
        alpha=par.alpha,
        auto=tip,
        cmd=tip,
        clutch=ZERO,
        desired=tip,
        goal=goals.start(config.scene),
        aan=assist.AanState(),
        fixed=assist.FixedState(),
        control=ControlState(),
        tip=tip,
        velocity=ZERO,
        mode="rate",
    )


def switch(state: ControllerState, paradigm: Paradigm) -> ControllerState:
    """Change paradigm mid-trial; the weights ramp so d stays continuous."""
    return _replace(state, paradigm=paradigm)


def _replace(s: ControllerState, **kw: object) -> ControllerState:
    return replace(s, **kw)  # type: ignore[arg-type]


def _clamp(p: Vec3, ws: Workspace) -> Vec3:
    r = num.hypot(p[0], p[1])
    inside = r <= ws.xy_max
    z = num.minimum(num.maximum(p[2], ws.z_min), ws.z_max)
    if num.all_(inside):
        return (p[0], p[1], z)
    safe = num.where(inside, 1.0, r)
    return (
        num.where(inside, p[0], p[0] * ws.xy_max / safe),
        num.where(inside, p[1], p[1] * ws.xy_max / safe),
        z,
    )


def tick(
    state: ControllerState, inp: TickInput, dt: float, *, config: ControlConfig
) -> tuple[ControllerState, TickOutput]:
    """One control period. Pure: the same (state, input, dt) always give the same result.

    Per run in a batch (:mod:`app.core.num`): the measurements, the operator's vector and
    levels and any numeric parameter may be (N,) arrays; the paradigm, the device, the mode
    and ``hold`` are the batch's.
    """
    cfg = config
    tip = inp.tip
    # tip velocity (low-passed) for damping and the readouts
    a_v = 1.0 - num.exp(-dt / cfg.velocity_tau_s)
    v0 = state.velocity
    if state.tick:
        inv = 1.0 / dt
        rx, ry, rz = (
            (tip[0] - state.tip[0]) * inv,
            (tip[1] - state.tip[1]) * inv,
            (tip[2] - state.tip[2]) * inv,
        )
    else:
        rx = ry = rz = 0.0
    velocity: Vec3 = (
        v0[0] + a_v * (rx - v0[0]),
        v0[1] + a_v * (ry - v0[1]),
        v0[2] + a_v * (rz - v0[2]),
    )

    # goal selection
    grasped = (inp.holding_truth is not None) if cfg.use_grasp_sensor else inp.grasped
    par = state.paradigm
    gstate = goals.step_goal(
        state.goal,
        tip=tip,
        grasped=grasped,
        eversion_automated=par.eversion_automated,
        scene=cfg.scene,
        params=cfg.goal,
    )
    goal = gstate.goal

    # operator command c, re-indexed to d where the operator has no say (bumpless)
    mapping = cfg.mappings[inp.device]
    dev = to_robot(inp.vector, mapping)
    alpha = ramp(state.alpha, par.alpha, cfg.alpha_rate * dt)
    prev_d = state.desired
    if inp.hold:
        # stop where it is (DESIGN.md, "Safety"): the robot is slower than a rate command, so
        # the desired point runs ahead of the tip; the first tick of a hold moves it back to the
        # measured tip (steering error and eversion error zero) and later ticks keep it there
        prev_d = prev_d if state.held else _clamp(tip, cfg.workspace)
    if inp.mode == "position":
        base = (
            cfg.scene.start_tip[0] + mapping.position_scale * dev[0],
            cfg.scene.start_tip[1] + mapping.position_scale * dev[1],
            cfg.scene.start_tip[2] + mapping.position_scale * dev[2],
        )
        clutch = state.clutch
        if state.mode != "position":  # entering position mode: keep c where it was
            clutch = (state.cmd[0] - base[0], state.cmd[1] - base[1], state.cmd[2] - base[2])
        if inp.hold:
            clutch = (prev_d[0] - base[0], prev_d[1] - base[1], prev_d[2] - base[2])
        else:
            on = (alpha[0] >= 1.0, alpha[1] >= 1.0, alpha[2] >= 1.0)
            clutch = (
                num.where(on[0], prev_d[0] - base[0], clutch[0]),
                num.where(on[1], prev_d[1] - base[1], clutch[1]),
                num.where(on[2], prev_d[2] - base[2], clutch[2]),
            )
        cmd = (base[0] + clutch[0], base[1] + clutch[1], base[2] + clutch[2])
    else:
        clutch = state.clutch
        if inp.hold:
            cmd = prev_d
        else:
            g = mapping.rate_gain * dt
            c = state.cmd
            cmd = (
                num.where(alpha[0] >= 1.0, prev_d[0], c[0]) + g * dev[0],
                num.where(alpha[1] >= 1.0, prev_d[1], c[1]) + g * dev[1],
                num.where(alpha[2] >= 1.0, prev_d[2], c[2]) + g * dev[2],
            )
    cmd = _clamp(cmd, cfg.workspace)

    # autonomous command and the blend
    if inp.hold:
        auto, desired = state.auto, prev_d
    else:
        auto = autonomy_step(
            state.auto,
            goal,
            prev_d,
            alpha,
            steer_step=cfg.auto_steer_speed * dt,
            evert_step=cfg.auto_evert_speed * dt,
        )
        desired = blend(alpha, auto, cmd)

    # guidance force toward the goal
    dx, dy, dz = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    m = num.sqrt(dx * dx + dy * dy + dz * dz)
    aan, fixed, magnitude = _NO_AAN, _NO_FIXED, 0.0
    if par.guidance == "assist-as-needed":
        g0 = state.goal.goal
        jumped = (goal[0] != g0[0]) | (goal[1] != g0[1]) | (goal[2] != g0[2])
        aan, magnitude = assist.aan_step(
            state.aan, m=m, t=state.t + dt, dt=dt, params=cfg.aan, fresh=jumped
        )
    elif par.guidance == "fixed":
        speed = num.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
        fixed, magnitude = assist.fixed_step(state.fixed, m=m, speed=speed, dt=dt, params=cfg.fixed)
    magnitude = 0.0 if inp.hold else num.where(gstate.phase == "done", 0.0, magnitude)
    force = assist.toward(goal, tip, magnitude)

    # inverse kinematics and closed loop
    control, motor, psi = control_step(
        state.control, desired, tip, inp.pressure, dt, gains=cfg.gains
    )
    if inp.hold:
        motor = hold_brake(motor, tip=tip, velocity=velocity, damping=cfg.hold_damping)

    new = ControllerState(
        paradigm=par,
        alpha=alpha,
        auto=auto,
        cmd=cmd,
        clutch=clutch,
        desired=desired,
        goal=gstate,
        aan=aan,
        fixed=fixed,
        control=control,
        tip=tip,
        velocity=velocity,
        mode=inp.mode,
        t=state.t + dt,
        tick=state.tick + 1,
        held=inp.hold,
    )
    out = TickOutput(
        desired=desired,
        goal=goal,
        force=force,
        force_device=to_device_force(force, mapping),
        distance=m,
        stiffness=aan.k,
        phase=gstate.phase,
        item=gstate.item + 1,
        motor=motor,
        psi=psi,
    )
    return new, out
