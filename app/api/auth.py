"""Two roles with one token each; tokens compared in constant time."""

from __future__ import annotations

import secrets
import socket
from typing import Literal

from app.config import Settings

Role = Literal["experimenter", "operator"]


def with_tokens(settings: Settings) -> Settings:
    """Settings with both tokens filled in: generated where the settings left them empty."""
    update: dict[str, str] = {}
    if not settings.experimenter_token:
        update["experimenter_token"] = secrets.token_urlsafe(24)
    if not settings.operator_token:
        update["operator_token"] = secrets.token_urlsafe(24)
    return settings.model_copy(update=update) if update else settings


def role_for(token: str | None, settings: Settings) -> Role | None:
    """The role a token grants (the experimenter's also grants everything an operator may do)."""
    if not token:
        return None
    if settings.experimenter_token and secrets.compare_digest(
        token.encode(), settings.experimenter_token.encode()
    ):
        return "experimenter"
    if settings.operator_token and secrets.compare_digest(
        token.encode(), settings.operator_token.encode()
    ):
        return "operator"
    return None


def reachable_host(host: str) -> str:
    """The host to print in a URL for a server bound to ``host``.

    A wildcard bind (``0.0.0.0``, ``::``, empty) listens on every interface, but is no address
    a browser can open: print this machine's address on its default route (what a tablet on
    the lab's network reaches; a UDP ``connect`` only picks the route, it sends nothing), or
    loopback when there is no network. An IPv6 literal gets its brackets.
    """
    if host in ("0.0.0.0", "", "::"):
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.connect(("192.0.2.1", 9))  # TEST-NET-1: never routed anywhere real
                addr = str(s.getsockname()[0])
            if addr and not addr.startswith("0."):
                return addr
        except OSError:
            pass
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host


def console_urls(
    settings: Settings, *, port: int | None = None, scheme: str = "http"
) -> dict[Role, str]:
    """The two pages to open, with their tokens: the experimenter's page and the operator's
    console, on ``port`` (the bound one; default the settings'); ``https`` when served with
    TLS (the console then opens ``wss``)."""
    shown = reachable_host(settings.host)
    base = f"{scheme}://{shown}:{port if port is not None else settings.port}/"
    return {
        "experimenter": f"{base}experimenter.html?token={settings.experimenter_token}",
        "operator": f"{base}?token={settings.operator_token}",
    }
