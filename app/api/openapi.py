"""The OpenAPI document generated from the app (committed as openapi/openapi.json)."""

from __future__ import annotations

from typing import Any

from app.settings import Settings


def openapi_document() -> dict[str, Any]:
    from app.api.app import create_app

    return create_app(Settings()).openapi()
