"""What the wire interfaces (ASTM F3548-21 ``/uss``, InterUSS ``/flight_planning/v1``) share in routing:
their answers leave out absent optional fields instead of sending ``null`` (the interfaces' YAML
declares no field nullable)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi.routing import APIRoute


class WireRoute(APIRoute):
    """An :class:`APIRoute` whose response model is rendered with ``exclude_none`` (the router's
    ``route_class`` for the wire interfaces)."""

    def __init__(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        kwargs["response_model_exclude_none"] = True
        super().__init__(path, endpoint, **kwargs)


def camel_case_operation_id(route: APIRoute) -> str:
    """The operationId the InterUSS interfaces use: the handler's name in CamelCase (``get_status`` ->
    ``GetStatus``); a router's ``generate_unique_id_function``."""
    return "".join(word.capitalize() for word in route.name.split("_"))
