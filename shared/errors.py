"""Typed errors with stable codes, mapped to 4xx at the HTTP boundary (STYLE lesson 8)."""

from __future__ import annotations


class RhinoError(Exception):
    """Base of the project's typed errors: `code` is stable, `status` is the HTTP status it maps to."""

    code = "error"
    status = 400

    def __init__(self, detail: str, **extra: object) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra

    def as_dict(self) -> dict:
        return {"error": self.code, "detail": self.detail, **self.extra}


class InvalidInput(RhinoError):
    code = "invalid_input"
    status = 422


class NotFound(RhinoError):
    code = "not_found"
    status = 404


class NotReady(RhinoError):
    code = "not_ready"
    status = 503


class Conflict(RhinoError):
    code = "conflict"
    status = 409


class OutOfService(RhinoError):
    """The operator paused the robot (a battery change, §6): requests are refused with the reason."""
    code = "out_of_service"
    status = 409
