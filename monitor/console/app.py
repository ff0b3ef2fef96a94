"""The console's web application (Starlette): its pages, their JSON and their live updates.

Pages (static HTML, each with its script under ``/static``):

- ``/`` the hall: every rig a tile;
- ``/rig/<rig>`` a rig: its channels, each band's features against baseline and limits;
- ``/rig/<rig>/<channel>?band=d2&feature=peak`` a channel's trend;
- ``/alarms`` the alarm and command history;
- ``/login``.

Data: ``/api/fleet`` (the fleet's snapshot), ``/api/rig/<rig>``, ``/api/trend/<rig>/<channel>``
(the rig's trend queryable), ``/api/history`` (its alarms and commands queryables),
``/api/me``; ``POST /api/command``, ``/api/login``, ``/api/logout``. ``/api/events`` is a
server-sent event stream (sse-starlette): ``fleet`` (or with ``?rig=`` that rig's ``rig``,
with ``?view=commands`` neither) events at most `PUSH_PER_SECOND` times a second while
something changed, and a ``command`` event for every command outcome a rig publishes.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import orjson
from sse_starlette.sse import EventSourceResponse
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from .hub import COMMANDS, Hub, QueryError, key_part
from .users import Logins

STATIC = Path(__file__).parent / "static"
PUSH_PER_SECOND = 5.0
COOKIE = "gearwatch_console"
PAGE_SIZE = 50


def _json(data, status: int = 200) -> Response:
    return Response(orjson.dumps(data), status, media_type="application/json",
                    headers={"Cache-Control": "no-store"})


def _error(message: str, status: int = 400) -> Response:
    return _json({"error": message}, status)


def _page(name: str):
    async def page(request: Request) -> FileResponse:
        return FileResponse(STATIC / f"{name}.html", headers={"Cache-Control": "no-store"})
    return page


def _json_body(request: Request) -> bool:
    """Whether a post says it carries JSON: what a form of another site cannot send without
    the browser asking this server first (which it does not allow)."""
    return request.headers.get("content-type", "").split(";")[0].strip() == "application/json"


def _time(value: str | None, name: str) -> float | None:
    if not value:
        return None
    try:
        t = float(value)
    except ValueError:
        raise ValueError(f"{name} must be Unix seconds, got {value[:40]!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"{name} must be Unix seconds, got {value[:40]!r}")
    return t


def console_app(hub: Hub, logins: Logins | None = None, secure: bool = False,
                open_session=None) -> Starlette:
    """The application over ``hub``.

    Parameters
    ----------
    hub : Hub
    logins : Logins, optional
        Who may log in and give commands; None: a console that only shows.
    secure : bool
        Served over TLS: the login cookie is sent over TLS only.
    open_session : callable, optional
        ``open_session(operator, password) -> zenoh.Session``: each login gets its own Zenoh
        session, logged in as its operator (what a router's access control needs to let the
        commands through); None: commands go over the console's session.
    """

    def login_of(request: Request):
        return logins.get(request.cookies.get(COOKIE)) if logins is not None else None

    async def fleet(request: Request) -> Response:
        return _json(hub.fleet.snapshot())

    async def rig(request: Request) -> Response:
        name = request.path_params["rig"]
        detail = hub.fleet.detail(name)
        if detail is None:
            return _error(f"no rig {name!r} seen", 404)
        return _json({**detail, "features": hub.features(name)})

    async def trend(request: Request) -> Response:
        p = request.query_params
        parameters = {"channel": request.path_params["channel"], "band": p.get("band"),
                      "feature": p.get("feature"), "from": p.get("from"), "to": p.get("to"),
                      "level": p.get("level"), "points": p.get("points", "1000")}
        try:
            body = await run_in_threadpool(hub.trend, request.path_params["rig"], parameters)
        except ValueError as exc:
            return _error(str(exc))
        except QueryError as exc:
            return _error(str(exc), 502)
        return Response(body, media_type="application/json",
                        headers={"Cache-Control": "no-store"})

    async def history(request: Request) -> Response:
        p = request.query_params
        try:
            start, end = _time(p.get("from"), "from"), _time(p.get("to"), "to")
            page = int(p.get("page") or 0)
            size = int(p.get("size") or PAGE_SIZE)
            if page < 0 or not 1 <= size <= 1000:
                raise ValueError("page must be 0 or more and size from 1 to 1000")
            items = await run_in_threadpool(
                hub.history, p.get("rig") or None, p.get("channel") or None,
                p.get("level") or None, start, end)
        except ValueError as exc:
            return _error(str(exc))
        except KeyError:
            return _error(f"level must be normal, alert, danger or sensor_fault, "
                          f"got {p.get('level')[:40]!r}")
        except QueryError as exc:
            return _error(str(exc), 502)
        return _json({"total": len(items), "page": page, "size": size,
                      "pages": max(1, -(-len(items) // size)),
                      "items": items[page * size:(page + 1) * size]})

    async def me(request: Request) -> Response:
        login = login_of(request)
        return _json({"logins": logins is not None,
                      "user": login.user if login else None,
                      "operator": login.operator if login else None})

    async def login(request: Request) -> Response:
        if logins is None:
            return _error("this console has no users: it only shows (start it with --users)",
                          403)
        if not _json_body(request):
            return _error("a login is posted as application/json", 415)
        try:
            form = orjson.loads(await request.body())
            user, password = str(form["user"]), str(form["password"])
        except (ValueError, KeyError, TypeError):
            return _error('expected {"user": …, "password": …}')
        known = await run_in_threadpool(logins.check, user, password)
        if known is None:
            return _error("unknown user or wrong password", 401)
        session = None
        if open_session is not None:
            try:
                session = await run_in_threadpool(open_session, known.operator, password)
            except Exception as exc:  # noqa: BLE001 - Zenoh's refusal, told to the person
                return _error(f"the Zenoh network refused the login of {known.operator}: "
                              f"{exc}", 401)
        token = logins.start(known, session)
        reply = _json({"user": known.name, "operator": known.operator})
        reply.set_cookie(COOKIE, token, max_age=int(logins.seconds), httponly=True,
                         samesite="strict", secure=secure)
        return reply

    async def logout(request: Request) -> Response:
        if logins is not None:
            logins.end(request.cookies.get(COOKIE))
        reply = _json({"user": None})
        reply.delete_cookie(COOKIE)
        return reply

    async def command(request: Request) -> Response:
        login = login_of(request)
        if login is None:
            return _error("log in to give commands", 401)
        if not _json_body(request):
            return _error("a command is posted as application/json", 415)
        try:
            body = orjson.loads(await request.body())
            rig, kind = body.pop("rig"), body.pop("command")
            if kind not in COMMANDS or not isinstance(rig, str) or not rig:
                raise ValueError(f"command must be one of {', '.join(COMMANDS)} with a rig")
            if hub.fleet.detail(rig) is None:
                raise ValueError(f"no rig {rig!r} seen")
            outcome = await run_in_threadpool(hub.command, rig, kind, body, login.operator,
                                              login.session)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            return _error(f"not a command: {exc}")
        except QueryError as exc:
            return _error(str(exc), 502)
        return _json(outcome)

    async def events(request: Request) -> Response:
        rig_name = request.query_params.get("rig")
        only_commands = request.query_params.get("view") == "commands"
        if rig_name:
            try:
                key_part(rig_name, "rig")
            except ValueError as exc:
                return _error(str(exc))

        async def stream():
            sent, heard = -1, hub.recent(0)[0]
            if rig_name:
                hub.watch_features(rig_name)
            try:
                while True:
                    heard, outcomes = hub.recent(heard)
                    for o in outcomes:
                        yield {"event": "command", "data": orjson.dumps(o).decode()}
                    if rig_name:
                        detail = hub.fleet.detail(rig_name)
                        if detail is not None:
                            detail["features"] = hub.features(rig_name)
                            yield {"event": "rig", "data": orjson.dumps(detail).decode()}
                    elif not only_commands and hub.fleet.version != sent:
                        snapshot = hub.fleet.snapshot()
                        sent = snapshot["version"]
                        yield {"event": "fleet", "data": orjson.dumps(snapshot).decode()}
                    await asyncio.sleep(1.0 / PUSH_PER_SECOND)
            finally:
                if rig_name:
                    hub.unwatch_features(rig_name)

        return EventSourceResponse(stream(), ping=15, headers={"Cache-Control": "no-store"})

    routes = [
        Route("/", _page("hall")),
        Route("/login", _page("login")),
        Route("/alarms", _page("alarms")),
        Route("/rig/{rig}", _page("rig")),
        Route("/rig/{rig}/{channel}", _page("trend")),
        Route("/api/fleet", fleet),
        Route("/api/rig/{rig}", rig),
        Route("/api/trend/{rig}/{channel}", trend),
        Route("/api/history", history),
        Route("/api/me", me),
        Route("/api/login", login, methods=["POST"]),
        Route("/api/logout", logout, methods=["POST"]),
        Route("/api/command", command, methods=["POST"]),
        Route("/api/events", events),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    return Starlette(routes=routes)
