"""The api's documentation pages, `/docs` (Swagger UI) and `/redoc`, served with their scripts and
styles from the api itself: FastAPI's defaults load them from a CDN, so on a robot network without
internet access `/docs` was a blank page (issue 16). The assets are the `fastapi-offline` package's
(Swagger UI 5, which reads the OpenAPI 3.1 schema FastAPI writes, and ReDoc), mounted at
`ASSETS_URL`; the pages are FastAPI's own `get_swagger_ui_html` and `get_redoc_html` pointed there.
"""

from __future__ import annotations

from importlib.resources import files

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/docs-assets"
ASSETS = files("fastapi_offline") / "static"


def add_docs_pages(app: FastAPI) -> None:
    """`/docs`, `/docs/oauth2-redirect` and `/redoc` with local assets (create the app with
    docs_url=None and redoc_url=None)."""
    app.mount(ASSETS_URL, StaticFiles(directory=str(ASSETS)), name="docs-assets")
    openapi = app.openapi_url or "/openapi.json"
    title = f"{app.title} - documentation"

    @app.get("/docs", include_in_schema=False)
    async def swagger() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi,
            title=title,
            oauth2_redirect_url="/docs/oauth2-redirect",
            swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS_URL}/favicon.png",
        )

    @app.get("/docs/oauth2-redirect", include_in_schema=False)
    async def oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=openapi,
            title=title,
            redoc_js_url=f"{ASSETS_URL}/redoc.standalone.js",
            redoc_favicon_url=f"{ASSETS_URL}/favicon.png",
            with_google_fonts=False,
        )
