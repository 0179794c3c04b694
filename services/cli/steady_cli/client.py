"""The REST client: one httpx session against the api's ``/api/v1`` routes, bearer token attached.

Every non-2xx answer raises :class:`ApiError`, which turns FastAPI's error bodies into readable lines
(``hyperparams.foo: unknown hyperparameter for sac``); a server that cannot be reached raises
:class:`ApiUnreachable`.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from http import HTTPStatus
from pathlib import Path
from types import TracebackType
from typing import Any

import httpx

API_PREFIX = "/api/v1"
DEFAULT_API_URL = "http://127.0.0.1:8000"

Progress = Callable[[int, int | None], None]
"""Called with (bytes received so far, total bytes or None when the server sent no length)."""

_LOCATIONS = {"query": "query parameter", "path": "path parameter", "header": "header"}


def _field(loc: object) -> str:
    """``["body", "hyperparams", "foo"]`` -> ``hyperparams.foo``; ``["query", "limit"]`` -> ``query
    parameter limit``."""
    if not isinstance(loc, list | tuple) or not loc:
        return ""
    parts = [str(part) for part in loc]
    head, rest = parts[0], parts[1:]
    if head == "body":
        return ".".join(rest) or "body"
    if head in _LOCATIONS and rest:
        return f"{_LOCATIONS[head]} {'.'.join(rest)}"
    return ".".join(parts)


def describe_detail(detail: object) -> list[str]:
    """Readable lines for a FastAPI ``detail``: a string, a list of validation errors, or a mapping."""
    if detail is None:
        return []
    if isinstance(detail, str):
        return [detail]
    if isinstance(detail, list):
        lines = []
        for item in detail:
            if isinstance(item, Mapping) and "msg" in item:
                field = _field(item.get("loc"))
                lines.append(f"{field}: {item['msg']}" if field else str(item["msg"]))
            else:
                lines.extend(describe_detail(item))
        return lines
    if isinstance(detail, Mapping):
        for key in ("message", "msg", "reason", "error"):
            if isinstance(detail.get(key), str):
                rest = {k: v for k, v in detail.items() if k != key}
                extra = ", ".join(f"{k}={v}" for k, v in rest.items())
                return [f"{detail[key]} ({extra})" if extra else str(detail[key])]
        return [", ".join(f"{k}: {v}" for k, v in detail.items())]
    return [str(detail)]


class ApiError(Exception):
    """The api answered with an error status; ``lines`` says what was wrong (field and reason)."""

    def __init__(self, method: str, path: str, status: int, detail: object) -> None:
        self.method = method
        self.path = path
        self.status = status
        self.detail = detail
        self.lines = describe_detail(detail)
        try:
            phrase = HTTPStatus(status).phrase
        except ValueError:
            phrase = "error"
        self.title = f"{method} {path}: {status} {phrase}"
        super().__init__("\n".join([self.title, *self.lines]))


class ApiUnreachable(Exception):
    """No HTTP answer at all: wrong URL, server down, timeout."""


def api_base(url: str) -> str:
    """The api's root URL without a trailing slash or ``/api/v1`` (both spellings are accepted)."""
    url = url.strip().rstrip("/")
    if url.endswith(API_PREFIX):
        url = url[: -len(API_PREFIX)]
    if not url.startswith(("http://", "https://")):
        raise ValueError(f"api URL {url!r} must start with http:// or https://")
    return url


class ApiClient:
    """A connection to one Steady api. Use as a context manager, or call :meth:`close`."""

    def __init__(
        self,
        url: str,
        token: str | None,
        *,
        timeout_s: float = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        headers = {"Accept": "application/json", "User-Agent": "steady-cli"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self.base_url = api_base(url)
        self._http = httpx.Client(
            base_url=self.base_url, headers=headers, timeout=timeout_s, transport=transport
        )

    def __enter__(self) -> ApiClient:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def request(
        self,
        method: str,
        path: str,
        *,
        json: object = None,
        params: Mapping[str, Any] | None = None,
    ) -> Any:
        """Send one request to ``/api/v1{path}`` (or ``path`` itself if it starts with ``/api`` or is a
        health route); return the decoded JSON body (None for an empty one)."""
        url = path if path.startswith(("/api/", "/healthz", "/readyz")) else API_PREFIX + path
        query = {k: v for k, v in (params or {}).items() if v is not None}
        try:
            response = self._http.request(method, url, json=json, params=query)
        except httpx.HTTPError as exc:
            raise ApiUnreachable(f"{method} {self.base_url}{url}: {exc or type(exc).__name__}") from exc
        if response.status_code >= 400:
            raise ApiError(method, url, response.status_code, _error_detail(response))
        if not response.content:
            return None
        try:
            return response.json()
        except ValueError:
            return response.text

    def get(self, path: str, **params: Any) -> Any:
        return self.request("GET", path, params=params)

    def post(self, path: str, body: object = None) -> Any:
        return self.request("POST", path, json=body)

    def delete(self, path: str) -> Any:
        return self.request("DELETE", path)

    def download(self, path: str, dest: Path, progress: Progress | None = None) -> int:
        """Stream ``/api/v1{path}`` into ``dest`` (written under a temporary name, then renamed).

        Returns the number of bytes written; ``progress`` is called after every chunk.
        """
        url = API_PREFIX + path
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", dir=dest.parent)
        done = 0
        try:
            with os.fdopen(fd, "wb") as out, self._http.stream("GET", url) as response:
                if response.status_code >= 400:
                    response.read()
                    raise ApiError("GET", url, response.status_code, _error_detail(response))
                length = response.headers.get("Content-Length")
                total = int(length) if length and length.isdigit() else None
                if progress:
                    progress(0, total)
                for chunk in response.iter_bytes(64 * 1024):
                    out.write(chunk)
                    done += len(chunk)
                    if progress:
                        progress(done, total)
            if total is not None and done != total:
                raise ApiUnreachable(f"GET {url}: connection closed after {done} of {total} bytes")
            os.replace(tmp_name, dest)
        except httpx.HTTPError as exc:
            raise ApiUnreachable(f"GET {self.base_url}{url}: {exc or type(exc).__name__}") from exc
        finally:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)
        return done

    def events(self, path: str) -> Iterator[tuple[str, Any]]:
        """Follow the server-sent events at ``/api/v1{path}``: yields (event name, data), data decoded
        from JSON where it parses. Ends when the server closes the stream."""
        url = API_PREFIX + path
        timeout = httpx.Timeout(self._http.timeout.connect, read=None)
        try:
            with self._http.stream(
                "GET", url, headers={"Accept": "text/event-stream"}, timeout=timeout
            ) as response:
                if response.status_code >= 400:
                    response.read()
                    raise ApiError("GET", url, response.status_code, _error_detail(response))
                event, data = "message", list[str]()
                for line in response.iter_lines():
                    if not line:
                        if data:
                            text = "\n".join(data)
                            try:
                                yield event, json.loads(text)
                            except ValueError:
                                yield event, text
                        event, data = "message", []
                    elif line.startswith(":"):
                        continue
                    else:
                        name, _, value = line.partition(":")
                        value = value.removeprefix(" ")
                        if name == "event":
                            event = value
                        elif name == "data":
                            data.append(value)
        except httpx.HTTPError as exc:
            raise ApiUnreachable(f"GET {self.base_url}{url}: {exc or type(exc).__name__}") from exc


def _error_detail(response: httpx.Response) -> object:
    """The body's ``detail`` (a 409 also lists the actions the run's state allows)."""
    try:
        body = response.json()
    except ValueError:
        return response.text.strip() or None
    if not isinstance(body, Mapping) or "detail" not in body:
        return body
    allowed = body.get("allowed_actions")
    if isinstance(allowed, list) and isinstance(body["detail"], str):
        return [
            body["detail"],
            f"allowed in state {body.get('state')}: {', '.join(map(str, allowed)) or 'nothing'}",
        ]
    return body["detail"]
