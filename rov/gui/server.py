"""The operator station's web server: FastAPI on uvicorn, one WebSocket per page.

- A pump task drains the source (the zenoh bridge, or a replayed log) at 20 Hz into the one
  :class:`~rov.gui.state.StateBuilder`; each page's WebSocket gets its own state at ``rate_hz`` (10 Hz)
  with every event it has not seen (events are never dropped).
- Commands are HTTP POSTs (``/api/mode``, ``/api/goal``, ``/api/inject``) validated with the services'
  own request models: a malformed one is a 422 naming the field and nothing is sent; otherwise a zenoh
  query whose reply (or refusal reason) is the response.
- Manual driving: the page holding manual control sends its command over its WebSocket at 10 Hz; the
  server publishes it at ``manual_hz``. The dead-man (:class:`~rov.gui.state.ManualControl`): no keep-alive
  for 0.5 s, or the WebSocket gone, and the server publishes zero, releases control and asks Njord to keep
  station.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import secrets
import time
import urllib.parse
import uuid
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any, Protocol

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from rov.gui.commands import COMMANDS, EVENT_BUTTONS, EVENT_TEMPLATES, CommandError, reply_ok
from rov.gui.state import ZERO, ClientCursor, ManualControl, RateLimiter, StateBuilder, services_from_tokens

STATIC = Path(__file__).parent / "static"
#: after manual control ends, the source is told "nobody drives by hand" this much later (the last zero
#: commands land first); a live bridge keeps its operator identity regardless (rov.gui.bridge)
IDENTITY_LINGER_S = 1.0
log = logging.getLogger("gui")


class Source(Protocol):
    """What the server reads from and commands through: :class:`rov.gui.bridge.LiveBridge` or
    :class:`rov.gui.replay.ReplaySource`."""

    vehicle: str
    commands: bool
    replay: bool
    scenario: dict[str, Any] | None
    last_wall: float | None

    def drain(self) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]], list[tuple[str, bool]]]: ...

    def query(self, key_template: str, payload: bytes, timeout_s: float = 3.0) -> dict[str, Any] | None: ...

    def publish_manual(self, cmd: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class Station:
    """The server's state: one builder, the manual-control dead-man, the pages connected."""

    def __init__(
        self,
        source: Source,
        rate_hz: float = 10.0,
        manual_hz: float = 20.0,
        deadman_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.source = source
        self.rate_hz = rate_hz
        self.manual_hz = manual_hz
        self.clock = clock
        self.builder = StateBuilder()
        self.manual = ManualControl(deadman_s)
        self.pages: dict[str, WebSocket] = {}
        self._seq = itertools.count(1)
        self._scenario_set = False
        self._released_at: float | None = None
        self.started = clock()
        if source.replay:
            source.reset = self.builder.reset  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ the pump
    def pump_once(self) -> None:
        samples, events, tokens = self.source.drain()
        if not self._scenario_set and self.source.scenario is not None:
            self.builder.set_scenario(self.source.scenario)
            self._scenario_set = True
        for svc, alive in services_from_tokens(tokens).items():
            self.builder.set_service(svc, alive)
        for row in getattr(self.source, "pending_track", ()):  # a replay's truth between two drains
            self.builder.update({"verdandi/truth": row})
        self.builder.update(samples, self.source.last_wall)
        for ev in events:
            self.builder.add_event(ev)

    def note(self, kind: str, message: str, **data: Any) -> None:
        """A line in every page's event log from the station itself (commands, replies, manual control)."""
        t = self.builder.latest.get("verdandi/clock", {}).get("t_s", 0.0)
        self.builder.add_event(
            {"source": "gui", "kind": kind, "t_s": t, "step": None, "message": message, "data": data}
        )

    def identity(self, on: bool) -> None:
        """Tell the source whether a page drives by hand (a source without the hook, a replay, ignores it)."""
        fn = getattr(self.source, "manual_identity", None)
        if fn is not None:
            fn(on)

    async def manual_tick(self) -> None:
        now = self.clock()
        cmd, why = self.manual.tick(now)
        if cmd is not None and self.source.commands:
            self.source.publish_manual(cmd)
        if why:
            await self.deadman(why)
        if self.manual.holder is None and self._released_at is None:
            self._released_at = now
        elif self.manual.holder is not None:
            self._released_at = None
        if self._released_at is not None and now - self._released_at > IDENTITY_LINGER_S:
            self.identity(False)  # a second after the last zero command: nobody drives by hand
        self.builder.set_manual(self.manual.info())

    async def deadman(self, why: str) -> None:
        """Control lost without a release: zero command now, then station keeping (the vehicle holds)."""
        self.note("deadman", f"manual control lost ({why}): zero command, station keeping")
        log.warning("manual control lost (%s): zero command, station keeping", why)
        if not self.source.commands:
            return
        for _ in range(3):
            self.source.publish_manual(dict(ZERO))
        from rov.gui.commands import mode_request

        reply = await asyncio.to_thread(
            self.source.query, COMMANDS["mode"][0], mode_request({"mode": "station_keeping"})
        )
        ok, text = reply_ok("mode", reply) if reply is not None else (False, "no reply from njord")
        self.note("mode_reply", f"station keeping after the dead-man: {text}", ok=ok)

    # ------------------------------------------------------------------ commands
    async def command(self, name: str, body: Any) -> tuple[int, dict[str, Any]]:
        """(HTTP status, response) of one command: 422 malformed (nothing sent), 403 view-only, 504 no reply,
        200 with the service's verdict otherwise."""
        key_template, validate, service = COMMANDS[name]
        try:
            payload = validate(body)
        except CommandError as exc:
            return 422, {"detail": str(exc), "command": name, "sent": False}
        if not self.source.commands:
            return 403, {
                "detail": "this station is a viewer only (replay or --view-only): nothing is sent",
                "sent": False,
            }
        reply = await asyncio.to_thread(self.source.query, key_template, payload)
        if reply is None:
            self.note(f"{name}_reply", f"no reply from {service}", ok=False)
            return 504, {"detail": f"no reply from {service} within 3 s (is it running?)", "sent": True}
        ok, text = reply_ok(name, reply)
        self.note(f"{name}_reply", f"{service}: {text}", ok=ok, request=payload.decode()[:200])
        return 200, {"ok": ok, "message": text, "reply": reply, "sent": True}

    # ------------------------------------------------------------------ pages
    def hello(self, client: str) -> dict[str, Any]:
        return {
            "type": "hello",
            "client": client,
            "vehicle": self.source.vehicle,
            "commands": self.source.commands,
            "replay": self.source.replay,
            "map": self.builder.static_map(),
            "buttons": EVENT_BUTTONS,
            "templates": EVENT_TEMPLATES,
            "rate_hz": self.rate_hz,
        }

    def page_state(self, cursor: ClientCursor, map_sent: list[bool]) -> dict[str, Any]:
        st = self.builder.snapshot(self.clock(), cursor)
        if not map_sent[0] and self._scenario_set:  # the scenario came after the page: send the map once
            st["map"] = self.builder.static_map()
            map_sent[0] = True
        if self.source.replay:
            st["replay"] = self.source.replay_info()  # type: ignore[attr-defined]
        return st

    async def on_page_message(self, client: str, ws: WebSocket, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        now = self.clock()
        if kind == "take":
            if not self.source.commands:
                await ws.send_json({"type": "manual_reply", "ok": False, "message": "viewer only"})
                return
            ok, text = self.manual.take(client, now)
            self.builder.set_manual(self.manual.info())
            if ok:
                self.identity(True)
                self.note("manual", f"manual control taken by page {client[:8]}")
            await ws.send_json({"type": "manual_reply", "ok": ok, "message": text, "version": self.manual.version})
        elif kind == "release":
            if self.manual.release(client):
                self.builder.set_manual(self.manual.info())
                if self.source.commands:
                    self.source.publish_manual(dict(ZERO))
                self.note("manual", f"manual control released by page {client[:8]}")
            await ws.send_json(
                {"type": "manual_reply", "ok": True, "message": "released", "version": self.manual.version}
            )
        elif kind == "drive":
            gap = now - self.manual.last_seen
            if self.manual.holder == client and gap > 0.3:
                log.info(
                    "keep-alive gap %.2f s (sent %.2f s ago by the page)",
                    gap,
                    (time.time() * 1000 - float(msg.get("sent_ms") or 0)) / 1000,
                )
            try:
                held = self.manual.keepalive(client, now, msg.get("cmd") or {})
            except ValueError as exc:
                await ws.send_json({"type": "error", "message": f"drive: {exc}"})
                return
            if not held:
                await ws.send_json({"type": "manual_reply", "ok": False, "message": "you do not hold manual control"})
        elif self.source.replay and kind in ("seek", "play", "pause", "speed"):
            self.source.control(kind, msg)  # type: ignore[attr-defined]
        else:
            await ws.send_json({"type": "error", "message": f"unknown message type {kind!r}"})


def same_origin(origin: str | None, host: str | None) -> bool:
    """A WebSocket from our own page (or from a non-browser client, which sends no Origin)."""
    if origin is None:
        return True
    return host is not None and origin.split("://", 1)[-1].rstrip("/") == host


#: the login cookie (a random session id; HttpOnly, SameSite=Strict so another site's page never sends it)
SESSION_COOKIE = "rov_station"

LOGIN_PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>rov-autonomy: log in</title>
<link rel="stylesheet" href="/static/style.css"></head><body><main style="max-width:28em;margin:4em auto">
<h1>Operator station</h1><p>This station is secured: give the operator token (the file gui-token.txt of the
deployment's security configuration).</p><form method="post" action="/login">
<input type="password" name="token" id="token" autofocus required autocomplete="current-password">
<button type="submit" id="login">Log in</button></form>{error}</main></body></html>"""


class Auth:
    """The station's users prove they hold the deployment's operator token before anything is shown or sent:
    once, on the login form (which sets a session cookie), or on each request as ``Authorization: Bearer``
    (scripts). Without a token (the unsecured local default) everyone is let in."""

    def __init__(self, token: str | None = None) -> None:
        self.token = token
        self._sessions: set[str] = set()

    @property
    def enabled(self) -> bool:
        return bool(self.token)

    def login(self, given: str) -> str | None:
        """A new session id for the right token, else None."""
        if not self.token or not secrets.compare_digest(given.strip().encode(), self.token.encode()):
            return None
        sid = secrets.token_urlsafe(24)
        self._sessions.add(sid)
        return sid

    def allowed(self, headers: Any, cookies: dict[str, str]) -> bool:
        if not self.enabled:
            return True
        bearer = headers.get("authorization", "")
        if bearer.lower().startswith("bearer ") and secrets.compare_digest(bearer[7:].strip().encode(),
                                                                            str(self.token).encode()):  # fmt: skip
            return True
        return cookies.get(SESSION_COOKIE, "") in self._sessions


def create_app(station: Station, auth: Auth | None = None) -> FastAPI:
    auth = auth or Auth()
    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        async def pump() -> None:
            while True:
                try:
                    station.pump_once()
                except Exception:
                    log.exception("pump failed")
                await asyncio.sleep(0.05)

        async def manual() -> None:
            period = 1.0 / station.manual_hz
            while True:
                try:
                    await station.manual_tick()
                except Exception:
                    log.exception("manual tick failed")
                await asyncio.sleep(period)

        tasks = [asyncio.create_task(pump()), asyncio.create_task(manual())]
        try:
            yield
        finally:
            for t in tasks:
                t.cancel()
            if station.manual.holder is not None and station.source.commands:
                station.source.publish_manual(dict(ZERO))
            await asyncio.to_thread(station.source.close)

    app = FastAPI(title="rov-autonomy operator station", lifespan=lifespan)
    app.state.station = station
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.middleware("http")
    async def require_login(request: Request, call_next: Any) -> Any:
        path = request.url.path
        public = path == "/login" or path.startswith("/static/")
        if not public and not auth.allowed(request.headers, request.cookies):
            if path == "/":
                return RedirectResponse("/login", status_code=303)
            return JSONResponse({"detail": "log in first (/login) or send Authorization: Bearer <token>",
                                 "sent": False}, status_code=401)  # fmt: skip
        return await call_next(request)

    @app.get("/login")
    async def login_form() -> HTMLResponse:
        return HTMLResponse(LOGIN_PAGE.format(error=""), headers={"Cache-Control": "no-store"})

    @app.post("/login")
    async def login(request: Request) -> Response:
        form = urllib.parse.parse_qs((await request.body()).decode(errors="replace"))
        sid = auth.login((form.get("token") or [""])[0])
        if sid is None:
            log.warning("operator station: a failed login from %s", request.client.host if request.client else "?")
            return HTMLResponse(LOGIN_PAGE.format(error='<p id="login-error">Wrong token.</p>'), status_code=401)
        r = RedirectResponse("/", status_code=303)
        r.set_cookie(SESSION_COOKIE, sid, httponly=True, samesite="strict")
        return r

    @app.get("/")
    async def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    async def state() -> dict[str, Any]:
        """The state a new page would get (for scripts and curl)."""
        return station.builder.snapshot(station.clock(), ClientCursor())

    @app.get("/api/map")
    async def map_() -> dict[str, Any]:
        return station.builder.static_map()

    async def run_command(name: str, request: Request) -> JSONResponse:
        # JSON only: a cross-site form cannot send this content type without a CORS preflight (which fails),
        # so another web page open in the operator's browser cannot command the vehicle
        if request.headers.get("content-type", "").split(";")[0].strip().lower() != "application/json":
            return JSONResponse({"detail": "Content-Type must be application/json", "sent": False}, status_code=415)
        try:
            body = await request.json()
        except ValueError:
            return JSONResponse({"detail": "body: not valid JSON", "sent": False}, status_code=422)
        code, out = await station.command(name, body)
        return JSONResponse(out, status_code=code)

    @app.post("/api/mode")
    async def mode(request: Request) -> JSONResponse:
        """Njord's mode: a NjordModeRequest ({mode, waypoints?, speed?})."""
        return await run_command("mode", request)

    @app.post("/api/goal")
    async def goal(request: Request) -> JSONResponse:
        """Frigg's goal: {end: {north, east, depth}} (absolute, as the scenario) or {delete_operation: i}."""
        return await run_command("goal", request)

    @app.post("/api/inject")
    async def inject(request: Request) -> JSONResponse:
        """One scenario event for Verdandi (docs/scenarios.md)."""
        return await run_command("inject", request)

    @app.websocket("/ws")
    async def ws_endpoint(ws: WebSocket) -> None:
        if not same_origin(ws.headers.get("origin"), ws.headers.get("host")):
            await ws.close(code=1008)  # a page of another site: browsers allow cross-site WebSockets
            return
        if not auth.allowed(ws.headers, ws.cookies):
            await ws.close(code=1008)  # not logged in
            return
        await ws.accept()
        client = uuid.uuid4().hex
        station.pages[client] = ws
        cursor, map_sent = ClientCursor(), [station._scenario_set]
        limiter = RateLimiter(station.rate_hz)

        async def sender() -> None:
            await ws.send_json(station.hello(client))
            while True:
                await asyncio.sleep(limiter.wait_s(station.clock()))
                if limiter.ready(station.clock()):
                    await ws.send_json(station.page_state(cursor, map_sent))

        send_task = asyncio.create_task(sender())
        try:
            while True:
                recv = asyncio.create_task(ws.receive_json())
                done, _ = await asyncio.wait({recv, send_task}, return_when=asyncio.FIRST_COMPLETED)
                if send_task in done:
                    recv.cancel()
                    send_task.result()  # raises why the sender stopped
                    break
                try:
                    msg = recv.result()
                except (ValueError, KeyError):
                    await ws.send_json({"type": "error", "message": "not a JSON object"})
                    continue
                if isinstance(msg, dict):
                    await station.on_page_message(client, ws, msg)
        except (WebSocketDisconnect, RuntimeError):
            pass
        except Exception:
            log.exception("page %s", client[:8])
        finally:
            send_task.cancel()
            station.pages.pop(client, None)
            if station.manual.release(client, "page disconnected"):
                await station.deadman("the page closed or its link was lost")

    return app
