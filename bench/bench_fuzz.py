"""The REST API fuzzed from its own OpenAPI: no 500, and every answer as the schema says.

A real server (``sgm serve`` in a subprocess: simulator, a temporary SQLite file, worker
processes, no 3D view) on loopback, with a participant, a session and a recorded trial in it.
Schemathesis (every check on) then runs against its ``/openapi.json`` once per role: the
experimenter's token, the operator's, the session's participant link, the 3D view's key (a
credential no REST route takes) and no token at all. Seeded and deterministic: a failure
reproduces from the commit.

    .venv/bin/python -m bench --only fuzz          # at length (the bench's table)
    .venv/bin/python -m bench.bench_fuzz --examples 2 --phases examples,coverage
                                                   # what tests/api/test_fuzz.py runs

Operations whose validity the schema cannot state (see ``schemathesis.toml``) keep every check
but the one that a schema-valid request must be taken.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

from app.api.view import view_key
from bench.serving import spawn_serve

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench" / "schemathesis.toml"
EXPERIMENTER, OPERATOR = "fuzz-experimenter-token", "fuzz-operator-token"
PHASES = "examples,coverage,fuzzing,stateful"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass(frozen=True)
class Served:
    url: str
    tokens: dict[str, str | None]  # role -> the bearer token it sends (None: no header)


def _seed(url: str) -> dict[str, str | None]:
    """A participant, a session with one stopped trial, and the tokens of every role."""
    h = {"Authorization": f"Bearer {EXPERIMENTER}"}
    with httpx.Client(base_url=url, headers=h, timeout=60) as c:
        p = c.post("/api/participants", json={"code": "F01", "expertise": "naive"})
        s = c.post(
            "/api/sessions",
            json={"participant_id": p.json()["id"], "paradigms": ["msae"], "seed": 1},
        ).json()
        trial = s["schedule"][0]["id"]
        c.post(f"/api/trials/{trial}/start").raise_for_status()
        c.post(f"/api/trials/{trial}/stop").raise_for_status()
        link = c.get(f"/api/sessions/{s['id']}/link").json()["token"]
    return {
        "experimenter": EXPERIMENTER,
        "operator": OPERATOR,
        "participant": link,
        "view-key": view_key(OPERATOR),
        "none": None,
    }


@contextmanager
def served(folder: Path) -> Iterator[Served]:
    """``sgm serve`` on a free loopback port, seeded, stopped at the end."""
    port = _free_port()
    env = {
        **os.environ,
        "SGM_EXPERIMENTER_TOKEN": EXPERIMENTER,
        "SGM_OPERATOR_TOKEN": OPERATOR,
        "SGM_DATABASE_URL": f"sqlite:///{folder / 'sgm.sqlite'}",
        "SGM_UNSAVED_DIR": str(folder / "unsaved"),
        "SGM_STUDIES_DIR": str(folder / "studies"),
        "SGM_REQUIRE_CONSENT": "0",
        "SGM_SERVER_NICE": "0",
    }
    log = (folder / "serve.log").open("wb")
    proc = spawn_serve(port, "--viser-port", "0", env=env, log=log, cwd=folder)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(1200):
            if proc.poll() is not None:
                raise RuntimeError(f"sgm serve exited: {(folder / 'serve.log').read_text()}")
            try:
                httpx.get(f"{url}/api/health", timeout=0.5)
                break
            except httpx.HTTPError:
                time.sleep(0.05)
        yield Served(url, _seed(url))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        log.close()


@dataclass(frozen=True)
class RoleRun:
    role: str
    ok: bool
    seconds: float
    summary: str  # schemathesis's test-case count line and its failures' lines
    output: str


def fuzz_role(
    url: str, role: str, token: str | None, *, examples: int, phases: str, seed: int
) -> RoleRun:
    """One schemathesis run as ``role``, every check on (``schemathesis.toml``); ok when it
    found nothing."""
    cmd = [
        str(Path(sys.executable).with_name("schemathesis")),
        "--config-file", str(CONFIG), "run", f"{url}/openapi.json",
        "--max-examples", str(examples), "--seed", str(seed),
        "--generation-deterministic", "--workers", "1",
        "--phases", phases, "--no-color", "--request-timeout", "300",
    ]  # fmt: skip
    if token is not None:
        cmd += ["--header", f"Authorization: Bearer {token}"]
    t0 = time.perf_counter()
    # in a folder of its own: schemathesis keeps a cache (.schemathesis/) where it runs
    with tempfile.TemporaryDirectory(prefix="sgm-fuzz-run-") as here:
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=here, check=False)
    seconds = time.perf_counter() - t0
    out = done.stdout + done.stderr
    lines = [ln.strip() for ln in out.splitlines()]
    summary = "; ".join(
        ln for ln in lines if re.match(r"(\d+ generated|❌ ST\d+|Tested:|Selected:)", ln)
    )
    return RoleRun(role, done.returncode == 0, seconds, summary, out)


def fuzz(*, examples: int, phases: str, seed: int = 1) -> list[RoleRun]:
    """Every role against one seeded server."""
    with tempfile.TemporaryDirectory(prefix="sgm-fuzz-") as tmp, served(Path(tmp)) as s:
        return [
            fuzz_role(s.url, role, token, examples=examples, phases=phases, seed=seed)
            for role, token in s.tokens.items()
        ]


def run(quick: bool = False) -> list[tuple[str, str]]:
    """The bench's rows: per role, the cases run and what was found."""
    runs = fuzz(examples=3 if quick else 30, phases="examples,coverage" if quick else PHASES)
    for r in runs:  # what failed, in full, before the table
        if not r.ok:
            print(f"-- fuzz as {r.role}:\n{r.output}")
    return [
        (f"fuzz as {r.role} ({r.seconds:.0f} s)", ("ok: " if r.ok else "FAILED: ") + r.summary)
        for r in runs
    ]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_fuzz", description=__doc__)
    p.add_argument("--examples", type=int, default=30, help="cases per operation and phase")
    p.add_argument("--phases", default=PHASES)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--role", action="append", help="only these roles (repeat)")
    args = p.parse_args(argv)
    failed = 0
    with tempfile.TemporaryDirectory(prefix="sgm-fuzz-") as tmp, served(Path(tmp)) as s:
        for role, token in s.tokens.items():
            if args.role and role not in args.role:
                continue
            r = fuzz_role(
                s.url, role, token, examples=args.examples, phases=args.phases, seed=args.seed
            )
            print(f"== {role}: {'ok' if r.ok else 'FAILED'} in {r.seconds:.1f} s: {r.summary}")
            if not r.ok:
                failed += 1
                print(r.output)
            sys.stdout.flush()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
