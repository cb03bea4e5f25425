"""``sgm serve`` with TLS: https and wss with a certificate made here, the printed URLs follow,
a bad certificate is a one-line error, and a wildcard bind without TLS warns."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import ssl
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
import websockets
from ports import free_port

from app.api.cli import check_tls, network_warnings
from app.client import ConsoleClient
from app.core.cliargs import CliError

ROOT = Path(__file__).resolve().parents[2]
TOKEN_E, TOKEN_O = "tls-experimenter", "tls-operator"


@pytest.fixture(scope="module")
def cert(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 (openssl from the system)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    d = tmp_path_factory.mktemp("tls")
    crt, key = d / "cert.pem", d / "key.pem"
    subprocess.run(
        [
            *("openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2"),
            *("-keyout", str(key), "-out", str(crt), "-subj", "/CN=127.0.0.1"),
            *("-addext", "subjectAltName=IP:127.0.0.1"),
        ],
        check=True,
        capture_output=True,
    )
    return crt, key


def _env(db: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SGM_")}
    return {
        **env,
        "SGM_DATABASE_URL": db,
        "SGM_EXPERIMENTER_TOKEN": TOKEN_E,
        "SGM_OPERATOR_TOKEN": TOKEN_O,
        "SGM_VISER_PORT": "0",
    }


def _announced(proc: subprocess.Popen[str]) -> list[str]:
    assert proc.stdout is not None
    out: list[str] = []
    for line in proc.stdout:  # ends with the process: the test then fails on the assertion
        out.append(line.rstrip("\n"))
        if "operator:" in line:
            return out
    raise AssertionError(f"no URLs: {out}")


def test_serve_with_tls_speaks_https_and_wss_and_injects_delay(
    tmp_path: Path, cert: tuple[Path, Path]
) -> None:
    crt, key = cert
    port = free_port()
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--ssl-certfile", str(crt), "--ssl-keyfile", str(key), "--delay-ms", "20"]
    proc = subprocess.Popen(
        cmd,
        env=_env(f"sqlite:///{tmp_path / 'sgm.sqlite'}"),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        lines = _announced(proc)
        base = f"https://127.0.0.1:{port}/"
        assert f"    experimenter: {base}experimenter.html?token={TOKEN_E}" in lines
        assert f"    operator:     {base}?token={TOKEN_O}" in lines
        ctx = ssl.create_default_context(cafile=str(crt))
        r = httpx.get(f"{base}api/health", verify=ctx, timeout=30)
        assert r.status_code == 200
        auth = {"Authorization": f"Bearer {TOKEN_O}"}
        net = httpx.get(f"{base}api/network", headers=auth, verify=ctx, timeout=30).json()
        assert net["active"] is True and net["command_delay_ms"] == net["state_delay_ms"] == 20
        with pytest.raises(httpx.HTTPError):  # plain http on the TLS port is no console
            httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=30)

        async def welcome() -> dict[str, object]:
            url = f"wss://127.0.0.1:{port}/ws/operator?token={TOKEN_O}"
            async with websockets.connect(url, ssl=ctx, open_timeout=30) as ws:
                frame: dict[str, object] = json.loads(await ws.recv())
            async with ConsoleClient(base, TOKEN_O, ssl_context=ctx, takeover=True) as c:
                assert c.url.startswith("wss://")  # the reference client follows https
                await c.sync_clock(pings=2, timeout=30)
            return frame

        assert asyncio.run(welcome())["type"] == "welcome"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_a_bad_certificate_is_one_line(tmp_path: Path, cert: tuple[Path, Path]) -> None:
    crt, _ = cert
    junk = tmp_path / "junk.pem"
    junk.write_text("not a key\n")
    assert check_tls(certfile=None, keyfile=None) is False
    with pytest.raises(CliError, match="needs --ssl-certfile"):
        check_tls(certfile=None, keyfile=str(junk))
    with pytest.raises(CliError, match="cannot use the TLS certificate") as exc:
        check_tls(certfile=str(crt), keyfile=str(junk))
    assert "\n" not in str(exc.value)
    with pytest.raises(CliError, match="cannot use the TLS certificate"):
        check_tls(certfile=str(tmp_path / "missing.pem"), keyfile=None)


def test_a_wildcard_bind_without_tls_warns_that_tokens_go_in_clear() -> None:
    assert network_warnings(host="127.0.0.1", tls=False) == []
    clear = network_warnings(host="0.0.0.0", tls=False)
    assert any("cross the network in clear" in w for w in clear)
    assert not any("in clear" in w for w in network_warnings(host="0.0.0.0", tls=True))
