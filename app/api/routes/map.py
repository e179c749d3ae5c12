"""/map: a self-contained, offline map page of the airspace and every operation (no tiles, no CDN).

The page is static HTML + JS + SVG served from ``app/api/static``; it reads only this service's own
endpoints (``/airspace``, ``/constraints``, ``/operations``, ``/volumes``, ``/operations/{id}/contract``)
from the browser. The page itself needs no token: when the API requires one, the page sends the bearer
token given in its URL fragment (``/map#token=...``) or kept in the browser's localStorage.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

STATIC = Path(__file__).resolve().parents[1] / "static"
_ASSETS = {"map.js": "text/javascript", "map.css": "text/css"}

router = APIRouter(include_in_schema=False)


@router.get("/map")
def map_page() -> FileResponse:
    """The map page (HTML)."""
    return FileResponse(STATIC / "map.html", media_type="text/html", headers={"Cache-Control": "no-cache"})


@router.get("/map/static/{name}")
def map_asset(name: str) -> FileResponse:
    """The page's script and stylesheet (a fixed list: nothing else under the folder is served)."""
    if name not in _ASSETS:
        raise HTTPException(status_code=404, detail="no such asset")
    return FileResponse(STATIC / name, media_type=_ASSETS[name], headers={"Cache-Control": "no-cache"})
