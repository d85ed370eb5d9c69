"""The web server: aiohttp on its own thread and event loop, never in the tick's way.

`WebServer` runs a `WebHub` on a thread of its own. The hub takes what the tick thread hands
over through two `Mailbox` es (frames, mission snapshots: drop-oldest, never waiting) and sends
it to every page connection; each connection has its own sender task and holds only the newest
frame and snapshot not yet sent, so a slow viewer skips frames and never delays the others or
the tick. Commands and acknowledgements (`controls.CommandChannel`) and the access rule
(`access.AccessControl`) are the hub's; a replayed flight record (`replay.RecordReplay`) feeds
the same boxes from a task on the loop.

Routes
------
``GET /``, ``/static/*``     the page (``static/``: plain HTML, CSS and JavaScript, no build step)
``GET /tree.svg``            the tree drawing, node ``<g id="n<k>">`` (`tree_view`)
``GET /api/info``            lab, instruments, stages, mode (live or replay), viewers
``GET /api/state``           the newest mission snapshot (JSON)
``POST /api/command``        ``Authorization: Bearer TOKEN``, JSON body as `controls.parse_command`;
                             answers with the bridge's first acknowledgement
``GET /ws``                  the page's WebSocket (below)

WebSocket messages. Page -> server (JSON): ``{"op": "hello", "token": T | null}`` first, then
``{"op": "command", "id": N, "command": ..., ...}`` and, replaying, ``{"op": "replay", "action":
"play" | "pause" | "seek" | "speed", "t": S, "speed": X}``. Server -> page: JSON ``hello`` (info,
access, a refused token's reason), ``access``, ``state``, ``ack`` (``id``, ``result``, ``reason``,
``final``), ``error`` (a malformed message), ``replay`` (position), ``refused`` (no room: the
socket closes); binary frames ``[uint32 big-endian n][n bytes of JSON header][JPEG]``, the
header holding ``seq``, ``t``, ``camera``, ``w``, ``h``, ``corners`` (px or null), ``stage``,
``target``.
"""

from __future__ import annotations

import asyncio
import json
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
from aiohttp import WSMsgType, web

from .access import AccessControl, AccessFull
from .controls import Answer, CommandChannel, CommandError, WebCommand, parse_command
from .handover import Mailbox
from .state import SIX_STAGES, FrameItem, MissionView
from .tokens import Principal, TokenError, verify_token

__all__ = ["STATIC_DIR", "PageInfo", "WebHub", "WebServer", "HubStats"]

STATIC_DIR = Path(__file__).resolve().parent / "static"
_HEADER = struct.Struct(">I")
_MAX_WS_MESSAGE = 16 * 1024
_MAX_BODY = 16 * 1024
_RELIABLE_BACKLOG = 200  # acks and access messages a connection may have unsent before it is dropped
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")


@dataclass(frozen=True)
class PageInfo:
    """What the page is told once: mode (``live``/``replay``), lab, instruments, defaults."""

    mode: str
    lab: str
    instruments: tuple[str, ...]
    inspect_s: float
    node_count: int
    record: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "lab": self.lab, "instruments": list(self.instruments),
                "inspect_s": self.inspect_s if math.isfinite(self.inspect_s) else None,
                "stages": list(SIX_STAGES), "node_count": self.node_count,
                "record": self.record}


@dataclass(frozen=True)
class HubStats:
    """Counters of the web path (a copy)."""

    frames_in: int
    frames_dropped: int
    frames_encoded: int
    frames_sent: int
    states_in: int
    clients: int
    refused_full: int
    latency_s: tuple[float, ...]
    encode_s: tuple[float, ...]


@dataclass(eq=False)
class _Client:
    ws: web.WebSocketResponse
    conn: int | None
    principal: Principal | None = None
    frame: bytes | None = None
    frame_handed_s: float = 0.0
    state: str | None = None
    reliable: deque = field(default_factory=deque)
    event: asyncio.Event = field(default_factory=asyncio.Event)
    raw_messages: deque = field(default_factory=lambda: deque(maxlen=64))  # arrival times, for the rate limit
    closed: bool = False


class WebHub:
    """The page's server side on one event loop (see the module docstring).

    Parameters
    ----------
    info : PageInfo
    svg : str or None
        The tree drawing (`tree_view.tree_svg`); None: no tree view.
    frames, states : Mailbox
        Filled by the tick thread's taps (or a replay).
    access : AccessControl or None
        The access rule (None when replaying: nothing to control).
    channel : CommandChannel or None
        The command path (None when replaying).
    secret : bytes or None
        The token secret (None: every token is refused).
    unix_time : callable () -> float
        For token expiries.
    state_hz : float
        Most snapshots per second sent to a page.
    jpeg_quality : int
    replay : object or None
        A `replay.ReplayPlayer`, started with the loop.
    """

    def __init__(self, *, info: PageInfo, svg: str | None, frames: Mailbox, states: Mailbox,
                 access: AccessControl | None, channel: CommandChannel | None, secret: bytes | None,
                 unix_time: Callable[[], float] = time.time, state_hz: float = 15.0, jpeg_quality: int = 80,
                 replay: Any = None) -> None:
        self.info = info
        self.svg = svg
        self.frames = frames
        self.states = states
        self.access = access
        self.channel = channel
        self.secret = secret
        self.unix_time = unix_time
        self.state_period_s = 1.0 / float(state_hz)
        self.jpeg_quality = int(jpeg_quality)
        self.replay = replay
        self.clients: set[_Client] = set()
        self.latest_view: MissionView | None = None
        self._latest_state_json: str | None = None
        self._state_event: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task] = []
        self._frames_encoded = 0
        self._frames_sent = 0
        self._refused_full = 0
        self._latency: deque[float] = deque(maxlen=2000)
        self._encode: deque[float] = deque(maxlen=2000)
        self._lock = threading.Lock()  # guards the stats copied by other threads

    # ------------------------------------------------------------------ lifecycle (loop thread)
    def app(self) -> web.Application:
        app = web.Application(client_max_size=_MAX_BODY, middlewares=[_headers])
        app.router.add_get("/", self._index)
        app.router.add_get("/tree.svg", self._tree)
        app.router.add_get("/api/info", self._api_info)
        app.router.add_get("/api/state", self._api_state)
        app.router.add_post("/api/command", self._api_command)
        app.router.add_get("/ws", self._ws)
        app.router.add_static("/static/", STATIC_DIR, show_index=False, follow_symlinks=False)
        return app

    def started(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach the mailboxes to ``loop`` and start the pumps."""
        self._loop = loop
        self._state_event = asyncio.Event()
        self.frames.attach(loop, self._on_frames)
        self.states.attach(loop, self._on_states)
        self._tasks.append(loop.create_task(self._state_pump()))
        self._tasks.append(loop.create_task(self._housekeeping()))
        if self.replay is not None:
            self._tasks.append(loop.create_task(self.replay.run(self)))
        if self.frames.put_count:
            self._on_frames()
        if self.states.put_count:
            self._on_states()

    async def shutdown(self) -> None:
        self.frames.detach()
        self.states.detach()
        for task in self._tasks:
            task.cancel()
        for client in list(self.clients):
            client.closed = True
            client.event.set()
            await client.ws.close(code=1001, message=b"the run has ended")

    # ------------------------------------------------------------------ tick-thread hand-overs
    def _on_frames(self) -> None:
        items: list[FrameItem] = self.frames.take()
        if not items:
            return
        item = items[-1]  # older ones were superseded before the loop came round
        if not self.clients:
            return  # nobody watches: no JPEG
        t0 = time.perf_counter()
        data = encode_frame(item, quality=self.jpeg_quality)
        with self._lock:
            self._encode.append(time.perf_counter() - t0)
            self._frames_encoded += 1
        for client in self.clients:
            client.frame, client.frame_handed_s = data, item.handed_s
            client.event.set()

    def _on_states(self) -> None:
        items: list[MissionView] = self.states.take()
        if items:
            self.latest_view = items[-1]
            self._latest_state_json = None
            if self._state_event is not None:
                self._state_event.set()

    async def _state_pump(self) -> None:
        event = self._state_event
        if event is None:
            return
        while True:
            await event.wait()
            event.clear()
            text = self.state_json()
            if text is not None:
                for client in self.clients:
                    client.state = text
                    client.event.set()
            await asyncio.sleep(self.state_period_s)

    def state_json(self) -> str | None:
        if self.latest_view is None:
            return None
        if self._latest_state_json is None:
            self._latest_state_json = json.dumps({"type": "state", **self.latest_view.as_dict()})
        return self._latest_state_json

    async def _housekeeping(self) -> None:
        while True:
            await asyncio.sleep(0.5)
            if self.channel is not None:
                self.channel.expire()
            if self.access is not None and self.access.update():
                self._send_access()

    # ------------------------------------------------------------------ sending
    def _queue(self, client: _Client, message: dict[str, Any]) -> None:
        if client.closed:
            return
        if len(client.reliable) >= _RELIABLE_BACKLOG:
            client.closed = True  # it reads nothing: let it go rather than hold its backlog
        else:
            client.reliable.append(json.dumps(message))
        client.event.set()

    def _send_access(self) -> None:
        if self.access is None:
            return
        for client in self.clients:
            if client.conn is not None:
                self._queue(client, {"type": "access", **self.access.view(client.conn).as_dict()})

    def broadcast(self, message: dict[str, Any]) -> None:
        """A JSON message to every connection (replay positions)."""
        for client in self.clients:
            self._queue(client, message)

    async def _writer(self, client: _Client) -> None:
        ws = client.ws
        try:
            while not client.closed:
                await client.event.wait()
                client.event.clear()
                while client.reliable and not client.closed:
                    await ws.send_str(client.reliable.popleft())
                if client.state is not None:
                    text, client.state = client.state, None
                    await ws.send_str(text)
                if client.frame is not None:
                    data, handed, client.frame = client.frame, client.frame_handed_s, None
                    await ws.send_bytes(data)
                    with self._lock:
                        self._frames_sent += 1
                        if handed:
                            self._latency.append(time.perf_counter() - handed)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass
        finally:
            client.closed = True
            if not ws.closed:
                await ws.close()

    # ------------------------------------------------------------------ HTTP
    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC_DIR / "index.html")

    async def _tree(self, request: web.Request) -> web.Response:
        if self.svg is None:
            raise web.HTTPNotFound(text="no tree drawing for this session")
        return web.Response(text=self.svg, content_type="image/svg+xml")

    async def _api_info(self, request: web.Request) -> web.Response:
        return web.json_response({**self.info.as_dict(), "viewers": len(self.clients),
                                  "max_viewers": None if self.access is None else self.access.max_connections})

    async def _api_state(self, request: web.Request) -> web.Response:
        text = self.state_json()
        if text is None:
            return web.json_response({"type": "state", "stage": None}, status=503)
        return web.Response(text=text, content_type="application/json")

    def _principal(self, token: object) -> Principal:
        if self.secret is None:
            raise TokenError("this executive has no token secret: no session token can be checked")
        return verify_token(token, self.secret, now=self.unix_time())

    async def _api_command(self, request: web.Request) -> web.Response:
        if self.channel is None or self.access is None:
            return web.json_response({"result": "REFUSED", "reason": "a replayed flight takes no commands"}, status=409)
        auth = request.headers.get("Authorization", "")
        token = auth[7:].strip() if auth.startswith("Bearer ") else None
        try:
            principal = self._principal(token)
        except TokenError as exc:
            return web.json_response({"result": "REFUSED", "reason": str(exc)}, status=401)
        try:
            body = json.loads(await request.text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            return web.json_response({"result": "REFUSED", "reason": f"the body is not JSON: {exc}"}, status=400)
        control = body.get("command") if isinstance(body, dict) else None
        allowed, why = self.access.may_command(principal, str(control))
        if not allowed:
            return web.json_response({"result": "REFUSED", "reason": why}, status=403)
        try:
            command = parse_command(body, instruments=self.info.instruments)
        except CommandError as exc:
            return web.json_response({"result": "REFUSED", "reason": str(exc)}, status=400)
        loop = asyncio.get_running_loop()
        first: asyncio.Future = loop.create_future()

        self.channel.send(command, _on_loop(loop, lambda a: first.done() or first.set_result(a)))
        try:
            answer = await asyncio.wait_for(first, timeout=5.0)
        except asyncio.TimeoutError:
            answer = Answer("NO_ANSWER", "the executive did not answer within 5 s")
        return web.json_response({"command": command.control, "summary": command.describe(), **answer.as_dict()})

    # ------------------------------------------------------------------ WebSocket
    def _origin_ok(self, request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return True  # not a browser (scripts, tests): the token still decides about commands
        return origin in (f"http://{request.host}", f"https://{request.host}")

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if not self._origin_ok(request):
            raise web.HTTPForbidden(text="this page's WebSocket only serves pages of the same origin")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=_MAX_WS_MESSAGE, compress=False)
        await ws.prepare(request)
        conn: int | None = None
        if self.access is not None:
            try:
                conn = self.access.connect()
            except AccessFull as exc:
                self._refused_full += 1
                await ws.send_str(json.dumps({"type": "refused", "message": str(exc)}))
                await ws.close(code=1013, message=b"full")
                return ws
        client = _Client(ws, conn)
        self.clients.add(client)
        writer = asyncio.get_running_loop().create_task(self._writer(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    if not self._rate_ok(client):
                        self._queue(client, {"type": "error", "message": "too many messages: at most 20 a second"})
                        continue
                    await self._on_message(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._queue(client, {"type": "error", "message": "the page sends JSON text messages only"})
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(client)
            client.closed = True
            client.event.set()
            if conn is not None and self.access is not None:
                self.access.leave(conn)
                self._send_access()
            writer.cancel()
        return ws

    def _rate_ok(self, client: _Client) -> bool:
        now = time.monotonic()
        q = client.raw_messages
        q.append(now)
        return len(q) < 40 or now - q[-40] >= 2.0

    async def _on_message(self, client: _Client, text: str) -> None:
        try:
            body = json.loads(text)
        except json.JSONDecodeError as exc:
            self._queue(client, {"type": "error", "message": f"not JSON: {exc}"})
            return
        if not isinstance(body, dict) or not isinstance(body.get("op"), str):
            self._queue(client, {"type": "error", "message": "expected a JSON object with an \"op\" "
                                                             "(hello, command, replay)"})
            return
        op = body["op"]
        if op == "hello":
            self._hello(client, body.get("token"))
        elif op == "command":
            self._command(client, body)
        elif op == "replay" and self.replay is not None:
            try:
                self.replay.control(body)
            except ValueError as exc:
                self._queue(client, {"type": "error", "message": str(exc)})
        else:
            self._queue(client, {"type": "error", "message": f"unknown op {op!r}; expected hello, command"
                                                             + (", replay" if self.replay is not None else "")})

    def _hello(self, client: _Client, token: object) -> None:
        token_error = ""
        if token is not None and self.access is not None and client.conn is not None:
            try:
                principal = self._principal(token)
            except TokenError as exc:
                token_error = str(exc)
            else:
                client.principal = principal
                self.access.identify(client.conn, principal)
        reply: dict[str, Any] = {"type": "hello", "info": self.info.as_dict(), "token_error": token_error}
        if self.access is not None and client.conn is not None:
            reply["access"] = self.access.view(client.conn).as_dict()
        self._queue(client, reply)
        self._send_access()
        text = self.state_json()
        if text is not None:
            client.state = text
            client.event.set()

    def _command(self, client: _Client, body: dict[str, Any]) -> None:
        request_id = body.get("id")
        if not (request_id is None or (isinstance(request_id, int) and not isinstance(request_id, bool))):
            self._queue(client, {"type": "error", "message": f"id: expected an integer; got {request_id!r}"})
            return
        control = body.get("command")

        def answer(a: Answer, summary: str = "") -> None:
            self._queue(client, {"type": "ack", "id": request_id, "command": control, "summary": summary,
                                 **a.as_dict()})

        if self.channel is None or self.access is None:
            answer(Answer("REFUSED", "a replayed flight takes no commands"))
            return
        principal = client.principal
        if principal is not None and self.unix_time() >= principal.expires_unix:
            answer(Answer("REFUSED", "refused: your session token has expired; ask the lab server for a new one"))
            return
        allowed, why = self.access.may_command(principal, str(control))
        if not allowed:
            answer(Answer("REFUSED", why))
            return
        try:
            command: WebCommand = parse_command(body, instruments=self.info.instruments)
        except CommandError as exc:
            answer(Answer("REFUSED", str(exc)))
            return
        self.channel.send(command, _on_loop(asyncio.get_running_loop(), lambda a: answer(a, command.describe())))

    # ------------------------------------------------------------------ figures
    def stats(self) -> HubStats:
        """The web path's counters and the newest latencies (any thread)."""
        with self._lock:
            return HubStats(self.frames.put_count, self.frames.dropped, self._frames_encoded, self._frames_sent,
                            self.states.put_count, len(self.clients), self._refused_full,
                            tuple(self._latency), tuple(self._encode))


def _on_loop(loop: asyncio.AbstractEventLoop, deliver: Callable[[Answer], Any]) -> Callable[[Answer], None]:
    """A `CommandChannel` reply (called on the tick thread) that runs ``deliver`` on ``loop``; a
    loop already closed (the server stopped) drops the answer."""
    def reply(answer: Answer) -> None:
        try:
            loop.call_soon_threadsafe(deliver, answer)
        except RuntimeError:
            pass

    return reply


def encode_frame(item: FrameItem, *, quality: int = 80) -> bytes:
    """The binary WebSocket message of a frame: header length, JSON header, JPEG."""
    ok, jpeg = cv2.imencode(".jpg", item.image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise ValueError("encode_frame: JPEG encoding failed")
    h, w = item.image.shape[:2]
    corners = None
    if item.corners is not None and all(math.isfinite(v) for v in item.corners.ravel()):
        corners = [[round(float(x), 2), round(float(y), 2)] for x, y in item.corners]
    header = json.dumps({"seq": item.seq, "t": round(item.t, 3), "camera": item.camera, "w": w, "h": h,
                         "corners": corners, "stage": item.stage, "target": item.target}).encode("utf-8")
    return _HEADER.pack(len(header)) + header + jpeg.tobytes()


@web.middleware
async def _headers(request: web.Request, handler: Callable) -> web.StreamResponse:
    response = await handler(request)
    if not isinstance(response, web.WebSocketResponse):
        response.headers.setdefault("Content-Security-Policy", _CSP)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("Cache-Control", "no-store")
    return response


class WebServer:
    """Runs a `WebHub` on its own thread and asyncio loop.

    Parameters
    ----------
    hub : WebHub
    host : str
    port : int
        0 picks a free port (`port` tells which once started).
    """

    def __init__(self, hub: WebHub, *, host: str, port: int) -> None:
        self.hub = hub
        self.host = host
        self.port = int(port)
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self, *, timeout_s: float = 10.0) -> "WebServer":
        """Start serving; raises OSError (e.g. the port is taken) if the server cannot listen."""
        self._thread = threading.Thread(target=self._main, name="labdrone-web", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise OSError(f"the web server did not start within {timeout_s:.0f} s")
        if self._error is not None:
            raise self._error
        return self

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - handed to start(); the flight goes on
            self._error = exc if isinstance(exc, OSError) else OSError(f"web server: {type(exc).__name__}: {exc}")
            self._ready.set()
        finally:
            loop.close()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        runner = web.AppRunner(self.hub.app(), access_log=None, handle_signals=False, shutdown_timeout=2.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port, backlog=128)
            try:
                await site.start()
            except OSError as exc:
                raise OSError(f"cannot listen on {self.host}:{self.port}: {exc.strerror or exc}") from None
            server = getattr(site, "_server", None)
            if server is not None and server.sockets:
                self.port = int(server.sockets[0].getsockname()[1])
            self.hub.started(asyncio.get_running_loop())
            self._ready.set()
            await self._stop.wait()
            await self.hub.shutdown()
        finally:
            await runner.cleanup()

    def stop(self) -> None:
        """Close every page connection and stop the thread (idempotent)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(stop.set)
            except RuntimeError:
                pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
