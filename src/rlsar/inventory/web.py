"""``rlsar inventory serve``: a read-only web map of the inventory for the people on the floor.

A Starlette app (the ``rlsar[web]`` extra) served by uvicorn: one static page
(``map.html``: a top-down map per store and track with each tag's latest
estimate and region, green when localized, search by EPC or label, a tag's
history, the moved tags) over a JSON API under ``/api/`` that serves the same
data. It binds to loopback unless given a token; with a token every request
must carry it (``Authorization: Bearer …``, or ``?token=`` once, which sets a
cookie for the page's own requests), and one without it gets 401.
"""

from __future__ import annotations

import hmac
import json
import threading
from pathlib import Path
from typing import Any

from rlsar.errors import InputDataError, optional_import
from rlsar.inventory.store import LENGTH_COLUMNS, Inventory, TagRecord, iso_time, rounded_mm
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


def _tag_json(t: TagRecord) -> dict[str, Any]:
    region = t.region if t.region[0] is not None else (t.cx, t.cy, t.cz)
    return {"epc": t.epc, "label": t.label, "x": rounded_mm(t.x), "y": rounded_mm(t.y),
            "z": rounded_mm(t.z), "region": [rounded_mm(v) for v in region],
            "interval": [rounded_mm(v) for v in (t.cx, t.cy, t.cz)],
            "localized": t.converged_at is not None, "converged_at": t.converged_at,
            "converged_at_iso": iso_time(t.converged_at), "moved": t.moved,
            "last_seen": t.last_seen, "last_seen_iso": iso_time(t.last_seen),
            "store": t.site, "track": t.track}


def _row_json(row: dict[str, Any]) -> dict[str, Any]:
    """A history or run row for the API: lengths to the millimetre, each time also in ISO 8601."""
    out = {k: rounded_mm(v) if k in LENGTH_COLUMNS else v for k, v in row.items()}
    for key in ("t", "started_at", "finished_at"):
        if key in out:
            out[f"{key}_iso"] = iso_time(out[key])
    return out


def create_app(inventory: Inventory, *, token: str | None = None):
    """The web map's Starlette app over an open (read-only) inventory."""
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

    def sites(request: Request) -> JSONResponse:
        runs = query(inventory.runs)
        out: dict[tuple[str, str], dict[str, Any]] = {}
        for r in runs:  # newest first: the newest run's track bounds draw the map
            key = (r["store"], r["track"])
            if key not in out:
                settings = json.loads(r["settings"]) if r["settings"] else {}
                track = settings.get("track", {})
                out[key] = {"store": r["store"], "track": r["track"], "runs": 0,
                            "bounds": {"x": track.get("x", [0.0, 3.0]), "y": track.get("y", [0.0, 2.0])}}
            out[key]["runs"] += 1
        return JSONResponse(sorted(out.values(), key=lambda s: (s["store"], s["track"])))

    def tags(request: Request) -> JSONResponse:
        q = request.query_params.get("q", "").strip().lower()
        found = query(inventory.tags, site=request.query_params.get("store"),
                      track=request.query_params.get("track"))
        if q:
            found = [t for t in found if q in t.epc.lower() or q in (t.label or "").lower()]
        return JSONResponse([_tag_json(t) for t in found])

    def tag(request: Request) -> JSONResponse:
        epc = request.path_params["epc"]
        history = query(inventory.history, epc)
        if not history:
            return JSONResponse({"error": f"no tag {epc} in the inventory"}, status_code=404)
        known = [t for t in query(inventory.tags) if t.epc == epc]
        return JSONResponse({"tag": _tag_json(known[0]) if known else None,
                             "history": [_row_json(h) for h in history]})

    def moved(request: Request) -> JSONResponse:
        return JSONResponse([_tag_json(t) for t in query(inventory.tags) if t.moved])

    def runs(request: Request) -> JSONResponse:
        rows = query(inventory.runs)
        for r in rows:
            r.pop("settings", None)
            r["finished"] = r["finished_at"] is not None
        return JSONResponse([_row_json(r) for r in rows])

    def unknown(request: Request) -> JSONResponse:
        return JSONResponse({"error": f"no such API path: {request.url.path} (the API: /api/sites, "
                                      f"/api/tags, /api/tags/EPC, /api/moved, /api/runs)"},
                            status_code=404)

    from starlette.middleware import Middleware
    from starlette.middleware.base import BaseHTTPMiddleware

    async def unavailable(request: Request, exc: Exception) -> JSONResponse:
        """The database is down or unreadable: say so at once, in JSON; the next poll may work."""
        return JSONResponse({"error": str(exc)}, status_code=503)

    routes = [Route("/", page), Route("/api/sites", sites), Route("/api/tags", tags),
              Route("/api/tags/{epc}", tag), Route("/api/moved", moved), Route("/api/runs", runs),
              Route("/api/{rest:path}", unknown)]
    return Starlette(routes=routes, middleware=[Middleware(BaseHTTPMiddleware, dispatch=guard)],
                     exception_handlers={InputDataError: unavailable})


def serve(inventory: Inventory, host: str, port: int, *, token: str | None) -> None:
    """Serve the map until interrupted; beyond loopback a token is required."""
    if not is_loopback_host(host) and token is None:
        raise InputDataError(f"--bind {host}: serving beyond loopback needs --token-file")
    uvicorn = optional_import("uvicorn", "the web map")
    uvicorn.run(create_app(inventory, token=token), host=host, port=port, log_level="warning")
