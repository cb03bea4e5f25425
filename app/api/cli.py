"""``sgm serve``: the console, the control loop and the 3D view in one process."""

from __future__ import annotations

import argparse
import ipaddress
import logging
from typing import Any

from app.core.cliargs import CliError, add_param_argument

log = logging.getLogger("sgm.serve")


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    p = sub.add_parser(
        "serve",
        help="serve the browser console (options override SGM_* environment variables)",
    )
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1: loopback)")
    p.add_argument("--port", type=int, default=None, help="console port (default 8000)")
    p.add_argument(
        "--viser-port", type=int, default=None, help="3D view port (default 8080; 0 off)"
    )
    p.add_argument("--rate", type=float, default=None, help="control rate in Hz (default 100)")
    p.add_argument("--scene", default=None, help="scene file (JSON); default: the paper's layout")
    add_param_argument(p)
    p.add_argument("--robot", choices=("sim", "hardware"), default=None, help="default: sim")
    p.add_argument("--serial", default=None, help="hardware: serial port or pyserial URL")
    p.add_argument("--baud", type=int, default=None, help="hardware: baud rate (115200)")
    p.add_argument("--mocap-udp", default=None, help="hardware: tip stream host:port")
    p.add_argument("--base-T-mocap", default=None, help="hardware: 4x4 mocap-to-base JSON")
    p.add_argument("--mocap-scale", type=float, default=None, help="0.001 if mocap sends mm")
    p.set_defaults(func=_serve)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from app.api.app import create_app, server_config
    from app.api.auth import console_urls, with_tokens
    from app.config import Settings
    from app.devices.hardware import HardwareError

    overrides: dict[str, object] = {}
    for arg, key in (
        ("host", "host"),
        ("port", "port"),
        ("viser_port", "viser_port"),
        ("rate", "rate_hz"),
        ("scene", "scene_file"),
        ("robot", "robot"),
        ("serial", "serial_url"),
        ("baud", "serial_baud"),
        ("mocap_udp", "mocap_udp"),
        ("base_T_mocap", "base_t_mocap_file"),
        ("mocap_scale", "mocap_scale"),
    ):
        if getattr(args, arg) is not None:
            overrides[key] = getattr(args, arg)
    if args.param:
        overrides["params"] = dict(args.param)
    try:
        settings = with_tokens(Settings(**overrides))  # type: ignore[arg-type]
        app = create_app(settings)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(map(str, err["loc"]))
        msg = str(err["msg"]).removeprefix("Value error, ")
        raise CliError(f"{where}: {msg}" if where else msg) from None
    except (OSError, ValueError, HardwareError) as exc:
        raise CliError(str(exc).splitlines()[0]) from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not _is_loopback(settings.host):
        log.warning(
            "binding %s: reachable from the network; the 3D view (viser) has no authentication",
            settings.host,
        )
    urls = console_urls(settings)
    print("sgm console running. Open one of these in a browser:", flush=True)
    print(f"    experimenter: {urls['experimenter']}", flush=True)
    print(f"    operator:     {urls['operator']}", flush=True)
    if settings.viser_port:
        print(f"    3D view only: http://{settings.host}:{settings.viser_port}/", flush=True)
    uvicorn.Server(server_config(app, settings)).run()
    return 0
