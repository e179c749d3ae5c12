"""Use-case errors; the API maps each class to one HTTP status (app.api.errors)."""

from __future__ import annotations


class ServiceError(Exception):
    """Base class. ``problems`` lists every issue found (at least one)."""

    title = "Service error"

    def __init__(self, detail: str, problems: list[str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.problems = list(problems) if problems else [detail]


class InvalidInput(ServiceError):
    title = "Invalid input"


class NotFound(ServiceError):
    title = "Not found"


class Conflict(ServiceError):
    title = "Conflict"


class NoAirspace(ServiceError):
    title = "No airspace"

    def __init__(self) -> None:
        super().__init__("no airspace is loaded; PUT /airspace a scenario first")


class NotManager(ServiceError):
    """The caller is not the USS or operator that manages this entity (the API answers 403)."""

    title = "Forbidden"


class BadRequest(ServiceError):
    """A request the interface answers with 400 (e.g. a missing required query parameter)."""

    title = "Bad request"
