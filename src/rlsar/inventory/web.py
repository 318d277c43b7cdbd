"""``rlsar inventory serve``: the web map of the inventory for the people on the floor.

A Starlette app (the ``rlsar[web]`` extra) served by uvicorn: one static
page (``map.html``, no build step, nothing fetched from elsewhere: a top-down
map per store and track with its furniture, axes in metres, each tag's latest
position and region with its item name, moved tags with an arrow from their
old place, search, a tag's history) over a JSON API under ``/api/``. The page
polls ``/api/state`` and redraws within seconds of a new scan. The only write
is acknowledging a move (``POST /api/ack``), which takes a JSON body, so a
page on another origin cannot send it without the browser asking first.
It binds to loopback unless given a token; with a token every request must
carry it (``Authorization: Bearer …``, or ``?token=`` once, which sets a cookie
for the page's own requests), and one without it gets 401.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import re
import threading
from pathlib import Path
from typing import Any

from rlsar.errors import InputDataError, optional_import
from rlsar.inventory.export import STOCK_HEADER, csv_text, stock_rows
from rlsar.inventory.records import (
    LENGTH_COLUMNS,
    MISSING_AFTER_RUNS,
    iso_time,
    move_json,
    rounded_mm,
    tag_json,
)
from rlsar.inventory.store import Inventory
from rlsar.netaddr import is_loopback_host

PAGE = Path(__file__).with_name("map.html")
COOKIE = "rlsar_token"


def read_token(path: Path) -> str:
    """The token in ``--token-file``: its first line, which must not be empty."""
    try:
        text = path.read_text().strip()
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read the token file ({exc.strerror})") from None
    token = text.splitlines()[0].strip() if text else ""
    if len(token) < 16:
        raise InputDataError(f"{path}: the token must be at least 16 characters")
    return token


TOKEN_HELP = ("this inventory needs its token: open the map once as /?token=TOKEN (the browser "
              "keeps it in a cookie), or send the header Authorization: Bearer TOKEN; the token "
              "is the one in the file given to rlsar inventory serve --token-file")
TOKEN_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>rlsar inventory: token needed</title>
<style>body{font:16px/1.5 system-ui,sans-serif;max-width:36em;margin:2em auto;padding:0 1em}
code{background:#eee;padding:0 .2em}</style></head><body>
<h1>This inventory needs its token</h1>
<p>Open this page once with the token at the end of the address:
<code>/?token=YOUR-TOKEN</code>. The browser keeps it (a cookie), so the address works
without it afterwards.</p>
<p>Programs send the header <code>Authorization: Bearer YOUR-TOKEN</code>.</p>
<p>The token is the text in the file the store's administrator gave to
<code>rlsar inventory serve --token-file</code>.</p>
</body></html>"""


def _row_json(row: dict[str, Any]) -> dict[str, Any]:
    """A history or run row for the API: lengths to the millimetre, each time also in ISO 8601."""
    out = {k: rounded_mm(v) if k in LENGTH_COLUMNS else v for k, v in row.items()}
    for key in ("t", "started_at", "finished_at"):
        if key in out:
            out[f"{key}_iso"] = iso_time(out[key])
    return out


API_PATHS = ("/api/sites", "/api/tags", "/api/tags/EPC", "/api/stock.csv", "/api/moved", "/api/runs",
             "/api/state", "POST /api/ack")
MAX_ACK_BODY = 64 * 1024  # [bytes] an acknowledgement is a few EPCs
REQUEST_WAIT_S = 10  # [s] a body sent slower than this, or an idle kept-alive connection, is dropped
MAX_CONNECTIONS = 64  # open at once; past it the server answers 503 (slow clients cannot pile up)
MAX_HEADERS = 16 * 1024  # [bytes] a request's line and headers


def _same_origin(request: Any) -> bool:
    """A browser's ``Origin`` (when it sends one) names this server's own host and port."""
    origin = request.headers.get("origin")
    if origin is None:  # not a browser's cross-site request: curl, rlsar's own tests
        return True
    from urllib.parse import urlparse

    return urlparse(origin).netloc.lower() == request.headers.get("host", "").lower()


async def _bounded_body(request: Any, limit: int) -> bytes | None:
    """The request's body, or ``None`` once it passes ``limit`` bytes (the rest is never read)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        return None
    parts, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            return None
        parts.append(chunk)
    return b"".join(parts)


def create_app(inventory: Inventory, *, token: str | None = None,
               missing_after: int = MISSING_AFTER_RUNS):
    """The web map's Starlette app over an open inventory (opened read-only: no acknowledging).

    ``missing_after`` is how many of a track's latest runs must miss a tag for it to be missing.
    """
    optional_import("starlette", "the web map")
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, Response
    from starlette.routing import Route

    lock = threading.Lock()  # one SQLite connection serves every request thread

    def query(fn, *args, **kwargs):
        with lock:
            return fn(*args, **kwargs)

    def authorised(request: Request) -> bool:
        if token is None:
            return True
        header = request.headers.get("authorization", "")
        given = header[7:] if header.lower().startswith("bearer ") else \
            request.query_params.get("token") or request.cookies.get(COOKIE, "")
        return hmac.compare_digest(given.encode(), token.encode())

    async def guard(request: Request, call_next):
        if not authorised(request):
            if request.url.path.startswith("/api/"):
                return JSONResponse({"error": TOKEN_HELP}, status_code=401)
            return HTMLResponse(TOKEN_PAGE, status_code=401)
        response: Response = await call_next(request)
        if token is not None and request.query_params.get("token"):
            response.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return response

    def page(request: Request) -> HTMLResponse:
        return HTMLResponse(PAGE.read_text(encoding="utf-8"))

    def place(request: Request) -> tuple[str | None, str | None]:
        return request.query_params.get("store"), request.query_params.get("track")

    def sites(request: Request) -> JSONResponse:
        runs = query(inventory.runs)
        out: dict[tuple[str, str], dict[str, Any]] = {}
        for r in runs:  # newest first: the newest run's track bounds draw the map
            key = (r["store"], r["track"])
            if key not in out:
                settings = json.loads(r["settings"]) if r["settings"] else {}
                track = settings.get("track", {})
                out[key] = {"store": r["store"], "track": r["track"], "runs": 0,
                            "bounds": {"x": track.get("x", [0.0, 3.0]), "y": track.get("y", [0.0, 2.0])},
                            "timezone": settings.get("site", {}).get("timezone") or None,
                            "furniture": None, "last_run_at": r["started_at"],
                            "last_run_at_iso": iso_time(r["started_at"])}
            if out[key]["furniture"] is None and r["furniture"]:  # the newest run that had a scene
                out[key]["furniture"] = json.loads(r["furniture"])
            out[key]["runs"] += 1
        for site in out.values():
            site["furniture"] = site["furniture"] or []
        return JSONResponse(sorted(out.values(), key=lambda s: (s["store"], s["track"])))

    def tags(request: Request) -> JSONResponse:
        q = request.query_params.get("q", "").strip().lower()
        found = query(inventory.tags, *place(request), missing_after=missing_after)
        if q:
            found = [t for t in found if q in t.epc.lower() or q in (t.label or "").lower()]
        return JSONResponse([tag_json(t) for t in found])

    def tag(request: Request) -> JSONResponse:
        epc = request.path_params["epc"]
        history = query(inventory.history, epc)
        if not history:
            return JSONResponse({"error": f"no tag {epc} in the inventory"}, status_code=404)
        known = [t for t in query(inventory.tags, *place(request), missing_after=missing_after)
                 if t.epc == epc]
        return JSONResponse({"tag": tag_json(known[0]) if known else None,
                             "places": [tag_json(t) for t in known],
                             "history": [_row_json(h) for h in history]})

    def stock(request: Request) -> Response:
        tags = query(inventory.tags, *place(request), missing_after=missing_after)
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", "-".join(v for v in place(request) if v)) or "all"
        return Response(csv_text(STOCK_HEADER, stock_rows(tags)), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="stock-{name}.csv"'})

    def moved(request: Request) -> JSONResponse:
        every = request.query_params.get("all") in ("1", "true", "yes")
        return JSONResponse([move_json(m) for m in query(inventory.moves, *place(request),
                                                          open_only=not every)])

    def runs(request: Request) -> JSONResponse:
        rows = query(inventory.runs)
        for r in rows:
            r.pop("settings", None)
            r.pop("furniture", None)
            r["finished"] = r["finished_at"] is not None
        return JSONResponse([_row_json(r) for r in rows])

    def state(request: Request) -> JSONResponse:
        return JSONResponse({"stamp": query(inventory.change_stamp),
                             "can_ack": not inventory.readonly})

    async def ack(request: Request) -> JSONResponse:
        if inventory.readonly:
            return JSONResponse({"error": "this map is served read-only (the inventory could not "
                                          "be opened for writing): acknowledge with rlsar inventory "
                                          "ack EPC"}, status_code=403)
        media = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if media != "application/json":  # "text/plain; application/json" is a form another site may send
            return JSONResponse({"error": "POST /api/ack takes a JSON body "
                                          "(Content-Type: application/json)"}, status_code=415)
        if not _same_origin(request):
            return JSONResponse({"error": "POST /api/ack from another site's page is refused"},
                                status_code=403)
        try:
            body = await asyncio.wait_for(_bounded_body(request, MAX_ACK_BODY), REQUEST_WAIT_S)
        except TimeoutError:
            return JSONResponse({"error": f"POST /api/ack: the body took over {REQUEST_WAIT_S} s"},
                                status_code=408)
        if body is None:
            return JSONResponse({"error": f"POST /api/ack takes at most {MAX_ACK_BODY} bytes"},
                                status_code=413)
        try:
            data = json.loads(body)
        except ValueError:
            data = None
        epcs = data.get("epcs") if isinstance(data, dict) else None
        if not isinstance(epcs, list) or not epcs or not all(isinstance(e, str) for e in epcs):
            return JSONResponse({"error": 'POST /api/ack takes {"epcs": ["EPC", ...], "store": S, '
                                          '"track": T} (store and track optional)'}, status_code=400)
        store, track = data.get("store"), data.get("track")
        if not all(v is None or isinstance(v, str) for v in (store, track)):
            return JSONResponse({"error": "store and track must be strings"}, status_code=400)
        cleared = query(inventory.acknowledge, epcs, store, track)
        return JSONResponse({"cleared": cleared})

    def unknown(request: Request) -> JSONResponse:
        return JSONResponse({"error": f"no such API path: {request.method} {request.url.path} "
                                      f"(the API: {', '.join(API_PATHS)})"}, status_code=404)

    from starlette.middleware import Middleware
    from starlette.middleware.base import BaseHTTPMiddleware

    async def unavailable(request: Request, exc: Exception) -> JSONResponse:
        """The database is down or unreadable: say so at once, in JSON; the next poll may work."""
        return JSONResponse({"error": str(exc)}, status_code=503)

    routes = [Route("/", page), Route("/api/sites", sites), Route("/api/tags", tags),
              Route("/api/tags/{epc}", tag), Route("/api/stock.csv", stock),
              Route("/api/moved", moved), Route("/api/runs", runs),
              Route("/api/state", state), Route("/api/ack", ack, methods=["POST"]),
              Route("/api/{rest:path}", unknown, methods=["GET", "POST", "PUT", "DELETE", "PATCH"])]
    return Starlette(routes=routes, middleware=[Middleware(BaseHTTPMiddleware, dispatch=guard)],
                     exception_handlers={InputDataError: unavailable})


def serve(inventory: Inventory, host: str, port: int, *, token: str | None,
          missing_after: int = MISSING_AFTER_RUNS) -> None:
    """Serve the map until interrupted; beyond loopback a token is required."""
    if not is_loopback_host(host) and token is None:
        raise InputDataError(f"--bind {host}: serving beyond loopback needs --token-file")
    uvicorn = optional_import("uvicorn", "the web map")
    uvicorn.run(create_app(inventory, token=token, missing_after=missing_after), host=host,
                port=port, log_level="warning", timeout_keep_alive=REQUEST_WAIT_S,
                limit_concurrency=MAX_CONNECTIONS, h11_max_incomplete_event_size=MAX_HEADERS)
