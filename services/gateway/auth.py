"""Tokens and the control seat as FastAPI dependencies.

Two tokens: the operator token (drive, control, change the schedule; also
read) and the viewer token (read and stream). A token travels as
``Authorization: Bearer <token>``, an ``X-Token`` header, or ``?token=``
(what the printed URLs carry). A client names itself with ``X-Client-Id``
(one per browser tab or script) and ``X-Operator`` (a display name).
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Literal

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import APIKeyHeader, APIKeyQuery, HTTPAuthorizationCredentials, HTTPBearer

from .errors import ApiError
from .seat import SeatTaken

bearer = HTTPBearer(auto_error=False, description="operator or viewer token")
header_token = APIKeyHeader(name="X-Token", auto_error=False, description="operator or viewer token")
query_token = APIKeyQuery(name="token", auto_error=False, description="operator or viewer token")

Role = Literal["operator", "viewer"]


@dataclass
class Identity:
    role: Role
    client_id: str
    name: str


def role_of(token: str | None, operator_token: str, viewer_token: str) -> Role | None:
    if not token:
        return None
    t = token.encode()
    if operator_token and hmac.compare_digest(t, operator_token.encode()):
        return "operator"
    if viewer_token and hmac.compare_digest(t, viewer_token.encode()):
        return "viewer"
    return None


def _client(request: Request, role: Role) -> Identity:
    cid = (request.headers.get("x-client-id") or "").strip()[:64] or f"anonymous-{role}"
    name = (request.headers.get("x-operator") or "").strip()[:64] or cid
    return Identity(role, cid, name)


def require_viewer(
    request: Request,
    cred: HTTPAuthorizationCredentials | None = Depends(bearer),
    xtoken: str | None = Depends(header_token),
    qtoken: str | None = Depends(query_token),
) -> Identity:
    gw = request.app.state.gw
    token = (cred.credentials if cred else None) or xtoken or qtoken
    role = role_of(token, gw.operator_token, gw.viewer_token)
    if role is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a valid token is needed (the operator or viewer URL's ?token=, or Authorization: Bearer)"
            if not token else "this token is not valid for this gateway",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return _client(request, role)


def require_operator(ident: Identity = Depends(require_viewer)) -> Identity:
    if ident.role != "operator":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the viewer token can only watch; this needs the operator token")
    return ident


def require_seat(request: Request, ident: Identity = Depends(require_operator)) -> Identity:
    """Take (or renew) the control seat for this client, or 423 with who holds it."""
    try:
        request.app.state.gw.seat.acquire(ident.client_id, ident.name)
    except SeatTaken as e:
        raise ApiError(423, f"control is held by {e.holder.name!r}; wait until they release it",
                       holder=e.holder.name, since=e.holder.since) from None
    return ident
