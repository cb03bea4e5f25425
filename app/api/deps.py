"""Request dependencies: the settings, the runtime and the two bearer-token roles."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.api.auth import Role, role_for
from app.config import Settings
from app.live.runtime import Runtime

_bearer = HTTPBearer(auto_error=False, description="the token printed at start-up")


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_runtime(request: Request) -> Runtime:
    runtime: Runtime = request.app.state.runtime
    return runtime


SettingsDep = Annotated[Settings, Depends(get_settings)]
RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_401_UNAUTHORIZED,
        detail=message,
        headers={"WWW-Authenticate": "Bearer"},
    )


def require_experimenter(settings: SettingsDep, credentials: Credentials) -> Role:
    if credentials is None:
        raise _unauthorized(
            "send 'Authorization: Bearer <experimenter token>' (printed by sgm serve at start-up)"
        )
    if role_for(credentials.credentials, settings) != "experimenter":
        raise _unauthorized("wrong token: this needs the experimenter token")
    return "experimenter"


def require_operator(settings: SettingsDep, credentials: Credentials) -> Role:
    """The operator token, or the experimenter's (which can do anything the operator can)."""
    if credentials is None:
        raise _unauthorized(
            "send 'Authorization: Bearer <operator token>' (printed by sgm serve at start-up)"
        )
    role = role_for(credentials.credentials, settings)
    if role is None:
        raise _unauthorized("wrong token: this needs the operator or the experimenter token")
    return role


ExperimenterDep = Annotated[Role, Depends(require_experimenter)]
OperatorDep = Annotated[Role, Depends(require_operator)]
