"""The dashboard: one static page and its assets, served by the api (``GET /dashboard``).

The page carries no data, so it is served without a token; the browser keeps the token the user pasted
(localStorage) and sends it as ``Authorization: Bearer`` on every REST call the page makes. The files
live in ``dashboard/`` beside this module: plain HTML, CSS and JavaScript, no build step and nothing
fetched from outside (charts are drawn on a canvas). The app includes :data:`router`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

STATIC_DIR: Final[Path] = Path(__file__).with_name("dashboard")
"""Folder of the page and its assets."""

ASSETS: Final[dict[str, str]] = {
    "app.js": "text/javascript; charset=utf-8",
    "charts.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
"""The assets the page loads, with their media types; nothing else in the folder is served."""

HEADERS: Final[dict[str, str]] = {
    # The page only talks to the api that served it and loads nothing from elsewhere.
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}

router = APIRouter(tags=["dashboard"], include_in_schema=False)


@router.api_route("/dashboard", methods=["GET", "HEAD"])
def dashboard_page() -> FileResponse:
    """The dashboard's HTML page."""
    return FileResponse(STATIC_DIR / "index.html", media_type="text/html; charset=utf-8", headers=HEADERS)


@router.api_route("/dashboard/{asset}", methods=["GET", "HEAD"])
def dashboard_asset(asset: str) -> FileResponse:
    """One of the page's scripts or its stylesheet; 404 for any other name."""
    media_type = ASSETS.get(asset)
    if media_type is None:
        raise HTTPException(status_code=404, detail=f"no dashboard asset {asset!r}")
    return FileResponse(STATIC_DIR / asset, media_type=media_type, headers=HEADERS)
