"""``sgm bridge``: a device drives the robot over the WebSocket and feels the guidance.

The bridge connects as the operator (docs/protocol.md), streams the device's readings as
commands at ``--command-rate`` and renders the guidance on the device at ``--rate`` in a thread
of its own: every ``state`` carries the force law in force (:mod:`app.control.haptics`), and the
device loop evaluates it from the device's current position (:mod:`app.devices.haptic.render`),
through a passivity controller that bounds what a slow channel can inject. If the link drops or
goes quiet for the server's watchdog time the force goes to zero (the server holds the robot).
It ends on Ctrl-C, after ``--seconds``, or when the task is done, and prints a summary.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from app.client import ConsoleClient, Sight
from app.control.haptics import NO_LAW, law_from_dict
from app.control.mapping import DeviceMapping
from app.core.cliargs import CliError, positive
from app.core.vectors import ZERO, Vec3
from app.devices.haptic import DEVICES, DeviceError, HapticDevice, device_class
from app.devices.haptic.mapping import BridgeMapping, button, load_mapping, to_protocol
from app.devices.haptic.render import LocalRenderer
from app.devices.haptic.simulated import SimulatedHapticDevice
from app.operators.cli import operator_arg

_HINTS = {
    "unauthorized": "check --token (the operator or experimenter token `sgm serve` printed)",
    "operator_busy": "another operator is connected: add --takeover to replace it",
    "taken_over": "another operator took over",
}


_Window = tuple[float, int, float | None]  # start, device steps then, the last whole second's rate


@dataclass
class _Stats:
    """Filled by the device thread, read once at the end."""

    steps: int = 0
    started: float = 0.0
    ended: float = 0.0
    ages: list[float] = field(default_factory=list)
    err2: float = 0.0
    err_n: int = 0


def _mapping(args: argparse.Namespace) -> BridgeMapping:
    try:
        m = load_mapping(args.device, args.mapping)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.mode is not None:
        from dataclasses import replace

        m = replace(m, mode=args.mode)
    return m


def _open(args: argparse.Namespace, mapping: BridgeMapping) -> HapticDevice:
    if args.device == "simulated":
        if mapping.mode != "rate":
            raise CliError("the simulated operator works in rate mode: drop --mode position")
        from app.episode.trial import OPERATOR_SEED_OFFSET  # seeded as `sgm simulate` seeds it

        dev: HapticDevice = SimulatedHapticDevice(
            operator=args.operator, seed=args.seed + OPERATOR_SEED_OFFSET
        )
    else:
        try:
            dev = device_class(args.device)()
        except DeviceError as exc:
            raise CliError(str(exc)) from None
    try:
        dev.open()
    except DeviceError as exc:
        raise CliError(str(exc)) from None
    return dev


class Bridge:
    """One session: the device thread and the socket, sharing a :class:`LocalRenderer`."""

    def __init__(
        self,
        device: HapticDevice,
        *,
        mapping: BridgeMapping,
        rate_hz: float,
        command_hz: float,
        passivity: bool,
    ) -> None:
        self.device, self.mapping = device, mapping
        self.rate_hz, self.command_hz, self.passivity = rate_hz, command_hz, passivity
        self.lock = threading.Lock()
        self.running = threading.Event()
        self.stats = _Stats()
        self.renderer: LocalRenderer | None = None
        self.state_at = 0.0  # local clock when the state in use arrived
        self.state_force: Vec3 = ZERO  # its force_device
        self.buttons: tuple[bool, ...] = ()
        self.stale_s = 0.25
        self.latency_s = 0.0  # half the ping round trip

    # -- device thread -----------------------------------------------------------------
    def _device_loop(self) -> None:
        r = self.renderer
        assert r is not None
        period = 1.0 / self.rate_hz
        st = self.stats
        t0 = st.started = time.monotonic()
        last, prev_pos, k = t0, None, 0
        try:
            while self.running.is_set():
                now = time.monotonic()
                dt = max(now - last, 1e-6)
                last = now
                reading = self.device.read(dt)
                pos = reading.position
                vel = reading.velocity
                if vel is None:
                    p0 = prev_pos or pos
                    vel = ((pos[0] - p0[0]) / dt, (pos[1] - p0[1]) / dt, (pos[2] - p0[2]) / dt)
                prev_pos = pos
                with self.lock:
                    age = now - self.state_at
                    if age > self.stale_s:
                        r.drop_law()
                    out = r.step(
                        pos, vel, dt, clutch=button(reading.buttons, self.mapping, "clutch")
                    )
                    self.buttons = reading.buttons
                    server = self.state_force
                self.device.render(out.force)
                st.steps += 1
                st.ages.append(age + self.latency_s)
                e = [out.law_force[i] - server[i] for i in range(3)]
                st.err2 += e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
                st.err_n += 1
                k += 1
                time.sleep(max(0.0, t0 + k * period - time.monotonic()))
        finally:
            st.ended = time.monotonic()
            self.device.render(ZERO)

    # -- the socket ----------------------------------------------------------------------
    async def run(
        self,
        client: ConsoleClient,
        *,
        seconds: float | None,
        until_done: bool,
        stop: asyncio.Event,
    ) -> dict[str, Any]:
        w = client.welcome
        server = DeviceMapping(**_mapping_kwargs(w["mappings"][self.mapping.protocol_device]))
        self.renderer = LocalRenderer(mapping=self.mapping, server=server, passivity=self.passivity)
        self.stale_s = float(w.get("watchdog_ms", 250.0)) / 1000.0
        sim = self.device if isinstance(self.device, SimulatedHapticDevice) else None
        if sim is not None:
            from app.core.scene import Scene

            sim.scene = Scene.model_validate(w["scene"])
            sim.open()
        dt_tick = 1.0 / float(w["rate_hz"])
        loop = asyncio.get_running_loop()
        t_ping = loop.time()
        await client.ping()
        pong = await client.recv_type("pong", timeout=5.0)
        self.latency_s = (loop.time() - t_ping) / 2.0 if pong else 0.0
        self.state_at = time.monotonic()
        first: dict[str, Any] = {}
        last: dict[str, Any] = {}
        sent = 0

        async def receive() -> None:
            nonlocal first, last
            last_t: float | None = None
            sight = Sight()
            unknown_law = False
            while not stop.is_set():
                msg = await client.recv(timeout=None)
                kind = msg.get("type")
                if kind == "error" and msg.get("code") in _HINTS:
                    raise ConnectionError(msg["code"])
                if kind != "state":
                    continue
                try:
                    law = law_from_dict(msg["law"]) if "law" in msg else None
                except ValueError as exc:  # a law this side lacks (a lab's package): no force
                    if not unknown_law:
                        print(f"sgm bridge: not rendering the law: {exc}", file=sys.stderr)
                    unknown_law, law = True, NO_LAW
                with self.lock:
                    self.state_at = time.monotonic()
                    self.state_force = (0.0, 0.0, 0.0) if law is None else _vec(msg["force_device"])
                    if law is not None and self.renderer is not None:
                        self.renderer.on_state(law, msg.get("seq_ack"))
                if sim is not None:
                    step = dt_tick if last_t is None else max(dt_tick, msg["t"] - last_t)
                    last_t = msg["t"]
                    sim.observe(sight(msg), step)
                if not first:
                    first = msg
                last = msg
                if until_done and msg.get("done"):
                    stop.set()

        self.running.set()
        thread = threading.Thread(target=self._device_loop, name="sgm-bridge-device", daemon=True)
        thread.start()
        rx = asyncio.create_task(receive())
        t_start = loop.time()
        period, k = 1.0 / self.command_hz, 0
        estop_was = False
        window: _Window = (time.monotonic(), self.stats.steps, None)
        try:
            while not stop.is_set() and not rx.done():
                if seconds is not None and loop.time() - t_start >= seconds:
                    break
                with self.lock:
                    r = self.renderer
                    vec, buttons = r.vector, self.buttons
                    seq = client.seq + 1
                    r.on_sent(seq)
                if sim is not None:
                    grip, grasp = sim.buttons
                else:
                    grip = button(buttons, self.mapping, "gripper")
                    grasp = button(buttons, self.mapping, "grasped")
                estop = button(buttons, self.mapping, "estop")
                if estop and not estop_was:
                    await client.send({"type": "estop", "reason": "device button"})
                estop_was = estop
                link, window = self._link_figures(window)
                await client.command(
                    vec,
                    device=self.mapping.protocol_device,
                    mode=self.mapping.mode,
                    gripper=grip,
                    grasped=grasp,
                    link=link,
                )
                sent += 1
                k += 1
                await asyncio.sleep(max(0.0, t_start + k * period - loop.time()))
        finally:
            elapsed = loop.time() - t_start
            self.running.clear()
            await asyncio.to_thread(thread.join, 2.0)
            self.device.render(ZERO)
            rx.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError, Exception):
                await rx
        if rx.done() and not rx.cancelled() and isinstance(rx.exception(), ConnectionError):
            code = str(rx.exception())
            raise CliError(f"the server closed the link ({code}): {_HINTS.get(code, '')}")
        return self._summary(first, last, sent, elapsed, sim is not None)

    def _link_figures(self, window: _Window) -> tuple[dict[str, float] | None, _Window]:
        """For the server (its Link card and the trial's record): the device rate over the last
        whole second and the age of the state rendered last; ``None`` until a second passed."""
        now, st = time.monotonic(), self.stats
        start, steps, rate = window
        if now - start >= 1.0:
            window = (now, st.steps, (st.steps - steps) / (now - start))
            rate = window[2]
        if rate is None or not st.ages:
            return None, window
        return {"device_hz": round(rate, 1), "state_age_ms": round(st.ages[-1] * 1e3, 2)}, window

    def _summary(
        self, first: dict[str, Any], last: dict[str, Any], sent: int, elapsed: float, sim: bool
    ) -> dict[str, Any]:
        import numpy as np

        st = self.stats
        span = max(st.ended - st.started, 1e-9)
        ages = np.asarray(st.ages) * 1e3 if st.ages else np.zeros(1)
        r = self.renderer
        out: dict[str, Any] = {
            "device": self.device.name,
            "mode": self.mapping.mode,
            "device_rate_hz": round(st.steps / span, 1),
            "command_rate_hz": round(sent / max(elapsed, 1e-9), 1),
            "state_age_ms": {
                "p50": round(float(np.percentile(ages, 50)), 2),
                "p99": round(float(np.percentile(ages, 99)), 2),
            },
            "force_error_n": round(math.sqrt(st.err2 / max(st.err_n, 1)), 4),
            "passivity": self.passivity,
            "passivity_dissipated_j": round(r.po.dissipated, 4) if r else 0.0,
            "seconds": round(elapsed, 2),
        }
        if sim:
            done = bool(last.get("done"))
            out["completed"] = done
            out["execution_time_s"] = (
                round(float(last["t"]) - float(first["t"]), 2) if done and first else None
            )
        return out


def _mapping_kwargs(d: dict[str, Any]) -> dict[str, Any]:
    return {
        "axes": tuple(d["axes"]),
        "signs": tuple(d["signs"]),
        "deadzone": float(d["deadzone"]),
        "position_scale": float(d["position_scale"]),
        "rate_gain": float(d["rate_gain"]),
        "max_abs": float(d["max_abs"]),
        "f_max": float(d["f_max"]),
    }


def _vec(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


async def _session(
    args: argparse.Namespace, dev: HapticDevice, mapping: BridgeMapping
) -> dict[str, Any]:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    with contextlib.suppress(NotImplementedError, RuntimeError):
        loop.add_signal_handler(signal.SIGINT, stop.set)
    client = ConsoleClient(args.url, args.token, takeover=args.takeover)
    try:
        await client.connect()
    except ConnectionRefusedError:
        raise CliError(f"nothing listens at {args.url}: is `sgm serve` running there?") from None
    except ConnectionError as exc:
        code = str(exc).split(":")[0]
        raise CliError(f"refused ({code}): {_HINTS.get(code, exc)}") from None
    except (TimeoutError, OSError) as exc:
        raise CliError(f"cannot reach {args.url}: {exc}; is `sgm serve` running there?") from None
    except Exception as exc:  # websockets' handshake errors (bad URL, HTTP error)
        raise CliError(f"cannot connect to {args.url}: {exc}") from None
    try:
        bridge = Bridge(
            dev,
            mapping=mapping,
            rate_hz=args.rate,
            command_hz=args.command_rate,
            passivity=not args.no_passivity,
        )
        return await bridge.run(
            client, seconds=args.seconds, until_done=not args.keep_going, stop=stop
        )
    finally:
        await client.close()


def _calibrate(args: argparse.Namespace, dev: HapticDevice, mapping: BridgeMapping) -> int:
    """Print the live readings (device frame and the protocol vector) so axes can be checked."""
    end = None if args.seconds is None else time.monotonic() + args.seconds
    last = time.monotonic()
    while end is None or time.monotonic() < end:
        now = time.monotonic()
        r = dev.read(now - last)
        last = now
        vec = to_protocol(r.position, mapping)
        line = {
            "position": [round(x, 5) for x in r.position],
            "vector": [round(x, 5) for x in vec],
            "buttons": [int(b) for b in r.buttons],
        }
        print(json.dumps(line), flush=True)
        time.sleep(0.1)
    return 0


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    p = sub.add_parser("bridge", help="drive the robot with a device and feel the guidance")
    p.add_argument("--device", required=True, choices=DEVICES)
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the console's address")
    p.add_argument("--token", default=None, help="operator (or experimenter) token")
    p.add_argument("--takeover", action="store_true", help="replace a connected operator")
    p.add_argument("--rate", type=positive, default=1000.0, help="device loop, Hz (1000)")
    p.add_argument("--command-rate", type=positive, default=100.0, help="commands, Hz (100)")
    p.add_argument("--mode", choices=("position", "rate"), default=None)
    p.add_argument("--mapping", metavar="FILE", help="mapping JSON (default: the device's)")
    p.add_argument("--seconds", type=positive, default=None, help="stop after S seconds")
    p.add_argument("--keep-going", action="store_true", help="do not stop when the task is done")
    p.add_argument("--no-passivity", action="store_true", help="render without the controller")
    p.add_argument(
        "--operator",
        type=operator_arg,
        default="expert",
        metavar="expert|naive|FILE.json",
        help="the simulated device's hand: a built-in profile or a profile file (sgm operator)",
    )
    p.add_argument("--seed", type=int, default=0, help="the simulated operator's seed")
    p.add_argument("--calibrate", action="store_true", help="print live readings, no server")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    mapping = _mapping(args)
    if not args.calibrate and not args.token:
        raise CliError("--token is required (the operator token `sgm serve` printed)")
    dev = _open(args, mapping)
    try:
        if args.calibrate:
            try:
                return _calibrate(args, dev, mapping)
            except KeyboardInterrupt:
                return 0
        summary = asyncio.run(_session(args, dev, mapping))
    finally:
        dev.render(ZERO)
        dev.close()
    if args.json:
        print(json.dumps(summary))
    else:
        age = summary["state_age_ms"]
        print(
            f"{summary['device']} ({summary['mode']}): device {summary['device_rate_hz']} Hz, "
            f"commands {summary['command_rate_hz']} Hz, state age p50 {age['p50']} ms "
            f"p99 {age['p99']} ms, force error {summary['force_error_n']} N RMS",
            end="",
        )
        if "completed" in summary:
            done = "completed" if summary["completed"] else "NOT completed"
            print(
                f"; {done}"
                + (f" in {summary['execution_time_s']} s" if summary["completed"] else "")
            )
        else:
            print()
    return 0
