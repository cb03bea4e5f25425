"""The control tick: one pure, deterministic function of (state, input, dt).

    input device -> c;  goal selection -> g;  d = blend(c, a(g));  guidance force f;
    inverse kinematics + closed loop (d, tip) -> motor commands.

The live server, headless runs and replay all call :func:`tick`; the robot backend (simulator or
hardware) is stepped with its motor command outside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from app.control import goals, guidance
from app.control.guidance.law import Context
from app.control.lowlevel import ControlGains, ControlState, control_step, hold_brake
from app.control.mapping import DEFAULT_MAPPINGS, DeviceMapping, robot_axis, to_device_force
from app.control.paradigms import PRESETS, Paradigm, approach, autonomy_one, mix
from app.core import num
from app.core.kernel import per_run
from app.core.messages import Device, Mode, MotorCommand
from app.core.num import Flag
from app.core.scene import Scene
from app.core.vectors import ZERO, Vec3

if TYPE_CHECKING:
    from app.core.messages import Observation, OperatorCommand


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
    # each guidance law's parameters by its key (paths without the ``laws.``: ``aan.k_max``)
    laws: dict[str, Any] = field(default_factory=guidance.default_params)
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


def tick_input(command: OperatorCommand, obs: Observation, *, hold: bool = False) -> TickInput:
    """The tick's input from an operator command (its buttons: the levels in force) and the
    robot's latest observation."""
    return TickInput(
        vector=command.vector,
        mode=command.mode,
        device=command.device,
        gripper=command.gripper,
        grasped=command.grasped,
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
    stiffness: float  # the law's stiffness (N/m): assist-as-needed's k, corridor's k, else 0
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
    start: Vec3  # the tip where the current phase began
    law: Any  # the paradigm's guidance law's state (None: its start state, next tick)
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
        start=tip,
        law=None,
        control=ControlState(),
        tip=tip,
        velocity=ZERO,
        mode="rate",
    )


def switch(state: ControllerState, paradigm: Paradigm) -> ControllerState:
    """Change paradigm mid-trial; the weights ramp so d stays continuous. Another guidance law
    starts from its start state."""
    if paradigm.guidance != state.paradigm.guidance:
        return _replace(state, paradigm=paradigm, law=None)
    return _replace(state, paradigm=paradigm)


def _replace(s: ControllerState, **kw: object) -> ControllerState:
    return replace(s, **kw)  # type: ignore[arg-type]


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

    # the tip's velocity, the weights, the operator's command c, the autonomous command a, the
    # blend d and the distance to the goal: plain numbers (compiled per run for a batch)
    mapping = cfg.mappings[inp.device]
    v = inp.vector
    velocity = velocity_one(tip, state.tip, state.velocity, state.tick > 0, dt, cfg.velocity_tau_s)
    alpha, clutch, cmd, auto, desired, m = command_one(
        tip, (v[mapping.axes[0]], v[mapping.axes[1]], v[mapping.axes[2]]), mapping,
        state.alpha, par.alpha, cfg.alpha_rate, dt,
        inp.hold, state.held, inp.mode == "position", state.mode == "position",
        state.desired, state.cmd, state.clutch, cfg.scene.start_tip, cfg.workspace,
        state.auto, goal, cfg.auto_steer_speed, cfg.auto_evert_speed,
    )  # fmt: skip

    # guidance: the paradigm's law, from the context every law gets; no force in a hold or
    # after the task, whatever the law says
    law = guidance.get(par.guidance)
    if gstate is state.goal:  # (the common case: goal selection changed nothing)
        fresh: Flag = False
        start = state.start
    else:
        g0 = state.goal.goal
        fresh = (goal[0] != g0[0]) | (goal[1] != g0[1]) | (goal[2] != g0[2])
        start = num.where_vec(fresh, tip, state.start)
    ctx = Context(tip, goal, start, fresh, m, velocity, state.t + dt, dt)
    law_state = law.start() if state.law is None else state.law
    law_state, force, stiffness = law.step(law_state, ctx, cfg.laws[law.key])
    force = ZERO if inp.hold else num.where_vec(gstate.phase == "done", ZERO, force)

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
        start=start,
        law=law_state,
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
        stiffness=stiffness,
        phase=gstate.phase,
        item=gstate.item + 1,
        motor=motor,
        psi=psi,
    )
    return new, out


@per_run
def velocity_one(
    tip: Vec3, last: Vec3, velocity: Vec3, primed: bool, dt: float, tau: float
) -> Vec3:
    """The tip's velocity, low-passed over ``tau`` (fixed assistance's damping, the readouts),
    from the tip, the last tick's and the last velocity, if there was a last tick
    (``primed``); plain numbers (compiled as is for a batch)."""
    (x, y, z), (px, py, pz), (vx, vy, vz) = tip, last, velocity
    a = 1.0 - math.exp(-dt / tau)
    if primed:
        inv = 1.0 / dt
        rx, ry, rz = (x - px) * inv, (y - py) * inv, (z - pz) * inv
    else:
        rx = ry = rz = 0.0
    return (vx + a * (rx - vx), vy + a * (ry - vy), vz + a * (rz - vz))


@per_run
def command_one(
    tip: Vec3, dev: Vec3, mapping: DeviceMapping, alpha: Vec3, target: Vec3,
    alpha_rate: float, dt: float, hold: bool, held: bool, position: bool, was_position: bool,
    desired: Vec3, cmd: Vec3, clutch: Vec3, start: Vec3, ws: Workspace, auto: Vec3,
    goal: Vec3, auto_steer_speed: float, auto_evert_speed: float,
) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3, float]:  # fmt: skip
    """The tick's arithmetic from the measured tip to the desired point, on plain numbers
    (compiled as is for a batch): the tip; the device vector in robot axis order and the
    device mapping; the weights and their targets; the levels; the last d, c and clutch, the
    start tip, the workspace, the last a and the goal g. Returns (alpha, clutch, c, a, d,
    |g - tip|).
    """
    x, y, z = tip
    (dev_x, dev_y, dev_z), (sign_x, sign_y, sign_z) = dev, mapping.signs
    deadzone, position_scale = mapping.deadzone, mapping.position_scale
    (al_x, al_y, al_z), (to_x, to_y, to_z) = alpha, target
    (d_x, d_y, d_z), (c_x, c_y, c_z), (k_x, k_y, k_z), (s_x, s_y, s_z) = desired, cmd, clutch, start
    xy_max, z_min, z_max = ws.xy_max, ws.z_min, ws.z_max
    (a_x, a_y, a_z), (g_x, g_y, g_z) = auto, goal
    # operator command c, re-indexed to d where the operator has no say (bumpless)
    e0 = robot_axis(dev_x, sign_x, deadzone)
    e1 = robot_axis(dev_y, sign_y, deadzone)
    e2 = robot_axis(dev_z, sign_z, deadzone)
    step = alpha_rate * dt
    al0 = approach(al_x, to_x, step)
    al1 = approach(al_y, to_y, step)
    al2 = approach(al_z, to_z, step)
    if hold and not held:
        # stop where it is (docs/design.md, "Safety"): the robot is slower than a rate command, so
        # the desired point runs ahead of the tip; the first tick of a hold moves it back to the
        # measured tip (steering error and eversion error zero) and later ticks keep it there
        d_x, d_y, d_z = _in_workspace(x, y, z, xy_max, z_min, z_max)
    cl0, cl1, cl2 = k_x, k_y, k_z
    if position:
        b0 = s_x + position_scale * e0
        b1 = s_y + position_scale * e1
        b2 = s_z + position_scale * e2
        if not was_position:  # entering position mode: keep c where it was
            cl0, cl1, cl2 = c_x - b0, c_y - b1, c_z - b2
        if hold:
            cl0, cl1, cl2 = d_x - b0, d_y - b1, d_z - b2
        else:
            if al0 >= 1.0:
                cl0 = d_x - b0
            if al1 >= 1.0:
                cl1 = d_y - b1
            if al2 >= 1.0:
                cl2 = d_z - b2
        c0, c1, c2 = b0 + cl0, b1 + cl1, b2 + cl2
    elif hold:
        c0, c1, c2 = d_x, d_y, d_z
    else:
        g = mapping.rate_gain * dt
        c0 = (d_x if al0 >= 1.0 else c_x) + g * e0
        c1 = (d_y if al1 >= 1.0 else c_y) + g * e1
        c2 = (d_z if al2 >= 1.0 else c_z) + g * e2
    c0, c1, c2 = _in_workspace(c0, c1, c2, xy_max, z_min, z_max)

    # autonomous command and the blend
    if hold:
        a0, a1, a2, o0, o1, o2 = a_x, a_y, a_z, d_x, d_y, d_z
    else:
        a0, a1, a2 = autonomy_one(
            a_x, a_y, a_z, g_x, g_y, g_z, d_x, d_y, d_z, al0, al1, al2,
            auto_steer_speed * dt, auto_evert_speed * dt,
        )  # fmt: skip
        o0, o1, o2 = mix(al0, a0, c0), mix(al1, a1, c1), mix(al2, a2, c2)
    dx, dy, dz = g_x - x, g_y - y, g_z - z
    m = math.sqrt(dx * dx + dy * dy + dz * dz)
    return ((al0, al1, al2), (cl0, cl1, cl2), (c0, c1, c2), (a0, a1, a2), (o0, o1, o2), m)


def _in_workspace(
    x: float, y: float, z: float, xy_max: float, z_min: float, z_max: float
) -> tuple[float, float, float]:
    """The point clamped into the workspace: radially in (x, y), z into [z_min, z_max]."""
    r = math.sqrt(x * x + y * y)  # (products: compiled, the same bits)
    zz = z_min if z_min > z else z
    zz = z_max if z_max < zz else zz
    if r <= xy_max:
        return (x, y, zz)
    return (x * xy_max / r, y * xy_max / r, zz)
