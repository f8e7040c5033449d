"""Errors the API answers with a flat JSON body (``{"detail": "...", ...}``)."""

from __future__ import annotations

from typing import Any


class ApiError(Exception):
    def __init__(self, status_code: int, detail: str, **extra: Any):
        super().__init__(detail)
        self.status_code = status_code
        self.body = {"detail": detail, **extra}
