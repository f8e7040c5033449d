"""Episode control: start, pause, resume, reset."""

from __future__ import annotations

from enum import Enum

from fastapi import APIRouter, Depends, Request

from ..auth import Identity, require_seat
from ..errors import ApiError
from ..models import ControlOut, Problem, SeatTakenProblem
from . import ask, gw

router = APIRouter(prefix="/api/episode", tags=["episodes"])


class Op(str, Enum):
    start = "start"
    pause = "pause"
    resume = "resume"
    reset = "reset"


@router.post(
    "/{op}", response_model=ControlOut,
    summary="Start, pause, resume or reset the episode",
    responses={409: {"model": Problem, "description": "the arbiter refused (e.g. nothing to pause)"},
               423: {"model": SeatTakenProblem}, 403: {"model": Problem}, 503: {"model": Problem}},
)
async def control(op: Op, request: Request, ident: Identity = Depends(require_seat)) -> ControlOut:
    reply = await ask(gw(request).backend.control, op.value)
    if not reply.ok:
        raise ApiError(409, reply.error or f"{op.value} refused")
    return ControlOut(ok=True, status=reply.status, schedule=reply.schedule)
