"""Two roles with one token each; tokens compared in constant time."""

from __future__ import annotations

import secrets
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


def console_urls(settings: Settings, *, port: int | None = None) -> dict[Role, str]:
    host = settings.host
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else ("[::1]" if host == "::" else host)
    base = f"http://{shown}:{port if port is not None else settings.port}/"
    return {
        "experimenter": f"{base}?token={settings.experimenter_token}",
        "operator": f"{base}?token={settings.operator_token}",
    }
