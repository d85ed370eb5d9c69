"""The Groot2 live monitor: BehaviorTree.CPP's Groot2 protocol served from its own thread.

`GrootServer` lets Groot2 (or any client of that protocol: btview, a pyzmq script) show the tree a
run ticks and the status of each node as it runs. It owns a ZMQ REP socket on ``port`` (requests,
`labdrone.bt.groot_protocol`) and a PUB socket on ``port + 1`` (where BT.CPP announces reached
breakpoints; bound so a client finds both, never written to), both in its own thread.

Who calls it and in which order: the executive builds it from the `BuiltTree` before the run,
`start` binds (and raises `GrootUnavailable` when it cannot), the runner calls `after_tick` after
every tick from the tick thread, `stop` (from the same thread, once the tree no longer ticks)
lets a watching client see the final statuses, ends the thread and closes the sockets.

It never blocks a tick: `after_tick` takes the node statuses (`StatusProbe`, a few µs, nothing
when no status changed) and puts them in a slot under a lock held for the append only; the
server thread empties the slot when a request comes and does all the encoding there. While a
client watches (it asked within `HEARTBEAT_S`) the slot keeps every change since its last
request, so the "idle after" codes and the recorded transitions miss none; otherwise only the
latest statuses.
It answers T (tree), S (statuses), B (blackboards), r/t (recording, transitions), D (an empty
hook list), A/X (acknowledged: there is nothing to remove or disable); it refuses I, R and U
(hooks, breakpoints) with an error reply: the monitor shows the tree, it never stops or replaces
a node. It reads nothing but the tree, and writes nothing to it.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import deque
from collections.abc import Sequence
from typing import Self

import zmq

from labdrone.bt.builder import BuiltTree
from labdrone.bt.groot_protocol import (
    DEFAULT_PORT,
    MonitoredTree,
    Probe,
    ProtocolError,
    RequestHeader,
    RequestType,
    StatusBook,
    StatusProbe,
    blackboard_dump,
    error_reply,
    monitored_tree,
    reply_header,
)
from labdrone.bt.registry import NodeRegistry

__all__ = ["DEFAULT_PORT", "HEARTBEAT_S", "GrootServer", "GrootUnavailable"]

_LOG = logging.getLogger("labdrone.executive")
#: A client that has not asked anything for this long is gone (BT.CPP's default heartbeat delay).
HEARTBEAT_S = 5.0
_HOOKS_REFUSED = ("LabDrone's Groot2 monitor is read-only: hooks and breakpoints are not supported "
                  "(request {letter!r}); it shows the tree and its statuses, it never stops or replaces a node")


class GrootUnavailable(OSError):
    """The monitor could not listen (port taken, bad address)."""


class GrootServer:
    """Serves ``tree`` over the Groot2 protocol.

    Parameters
    ----------
    tree : BuiltTree
    registry : NodeRegistry, optional
        The registry the tree was built with (port defaults and the TreeNodesModel in the ``T`` reply).
    port : int
        REP port (default 1667, Groot2's); the PUB socket takes ``port + 1``. 0: any free pair.
    host : str
        Address to listen on (default loopback only).
    backlog : int
        Status changes kept between two requests of a watching client; older ones are dropped
        (the statuses stay right, the recorded transitions lose the oldest). While no client has
        asked for `HEARTBEAT_S`, only the latest statuses are kept.
    poll_ms : int
        How often the server thread looks at its stop flag (ms).
    """

    def __init__(self, tree: BuiltTree, *, registry: NodeRegistry | None = None, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", backlog: int = 1024, poll_ms: int = 50):
        if not (isinstance(port, int) and 0 <= port <= 65534):
            raise ValueError(f"GrootServer: port must be 0 (any) or 1..65534 (port + 1 is used too); got {port!r}")
        if backlog < 1:
            raise ValueError(f"GrootServer: backlog must be >= 1; got {backlog!r}")
        self.tree: MonitoredTree = monitored_tree(tree, registry=registry)
        self.host = host
        self.port = port
        self.uuid = uuid.uuid4().bytes
        self.requests = 0
        self._xml = self.tree.xml.encode("utf-8")
        self._probe = StatusProbe(self.tree.nodes)
        self._book = StatusBook(self.tree.uids)
        self._lock = threading.Lock()
        self._pending: deque[tuple[float, Probe]] = deque(maxlen=backlog)
        self._t_last = 0.0
        self._handed = 0  # probes handed over by the tick thread
        self._shown = 0  # of which a status reply has included this many
        self._last_request = -float("inf")  # time.monotonic() of the last request
        self._watched = False  # a client asked within HEARTBEAT_S: keep every change for it
        self._poll_ms = poll_ms
        self._stopping = threading.Event()
        self._bound = threading.Event()
        self._bind_error: str | None = None
        self._thread: threading.Thread | None = None

    # --- tick thread ---------------------------------------------------------------------------
    def after_tick(self, t: float) -> None:
        """Runner hook (tick thread): hand the statuses after the tick at clock time ``t`` (s) over."""
        self._t_last = t
        probe = self._probe.capture()
        if probe is not None:
            with self._lock:
                if not self._watched:  # nobody to show the changes to: the latest statuses suffice
                    self._pending.clear()
                self._pending.append((t, probe))
                self._handed += 1

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> Self:
        """Bind both sockets and start serving; raises GrootUnavailable when it cannot bind."""
        if self._thread is not None:
            raise RuntimeError("GrootServer.start: already started")
        self._thread = threading.Thread(target=self._run, name="groot2-monitor", daemon=True)
        self._thread.start()
        self._bound.wait()
        if self._bind_error is not None:
            self._thread.join()
            self._thread = None
            raise GrootUnavailable(self._bind_error)
        _LOG.info("Groot2 monitor on tcp://%s:%d (PUB %d)", self.host, self.port, self.port + 1)
        return self

    def stop(self, *, linger_s: float = 1.0, timeout_s: float = 2.0) -> None:
        """Stop serving and close the sockets (idempotent).

        The statuses are taken once more (the run's shutdown may have halted nodes), and a client
        that polled in the last two seconds gets up to ``linger_s`` to see them: the end of a run
        would otherwise fall between two polls.
        """
        thread = self._thread
        if thread is None:
            return
        self.after_tick(self._t_last)
        start = time.monotonic()
        if start - self._last_request < 2.0:
            while self._shown < self._handed and time.monotonic() - start < linger_s:
                time.sleep(0.01)
        self._stopping.set()
        thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def endpoint(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    # --- server thread -------------------------------------------------------------------------
    def _bind(self, ctx: zmq.Context) -> tuple[zmq.Socket, zmq.Socket]:
        rep = ctx.socket(zmq.REP)
        pub = ctx.socket(zmq.PUB)
        for sock in (rep, pub):
            sock.setsockopt(zmq.LINGER, 0)
        base = f"tcp://{self.host}"
        try:
            if self.port:
                rep.bind(f"{base}:{self.port}")
                pub.bind(f"{base}:{self.port + 1}")
                return rep, pub
            for _ in range(50):  # a random REP port whose successor is free for the PUB socket
                port = rep.bind_to_random_port(base, min_port=20000, max_port=60000)
                try:
                    pub.bind(f"{base}:{port + 1}")
                except zmq.ZMQError:
                    rep.unbind(rep.getsockopt_string(zmq.LAST_ENDPOINT))
                    continue
                self.port = port
                return rep, pub
            raise zmq.ZMQError(msg="no free pair of consecutive ports found")
        except zmq.ZMQError as exc:
            rep.close()
            pub.close()
            where = f"{self.host}:{self.port}/{self.port + 1}" if self.port else f"{self.host}:(any free pair)"
            raise GrootUnavailable(f"cannot serve the Groot2 monitor on {where}: {exc}") from None

    def _run(self) -> None:
        ctx = zmq.Context()
        try:
            try:
                rep, pub = self._bind(ctx)
            except Exception as exc:  # noqa: BLE001 - reported by start() in the calling thread
                self._bind_error = str(exc)
                return
            finally:
                self._bound.set()
            try:
                self._serve(rep)
            finally:
                rep.close()
                pub.close()
        finally:
            ctx.term()

    def _serve(self, rep: zmq.Socket) -> None:
        poller = zmq.Poller()
        poller.register(rep, zmq.POLLIN)
        while not self._stopping.is_set():
            if not poller.poll(self._poll_ms):
                self._watched = time.monotonic() - self._last_request < HEARTBEAT_S
                continue
            frames = rep.recv_multipart(zmq.NOBLOCK)
            try:
                reply = self.handle(frames)
            except Exception as exc:  # noqa: BLE001 - a REP socket must answer, and the flight goes on
                _LOG.warning("Groot2 monitor: request failed: %s", exc)
                reply = error_reply(f"LabDrone: {type(exc).__name__}: {exc}")
            rep.send_multipart(reply)

    def _drain(self) -> int:
        """Apply the probes handed over since the last request; how many were handed over in all."""
        with self._lock:
            pending = list(self._pending)
            self._pending.clear()
            handed = self._handed
        for t, probe in pending:
            self._book.apply(t, probe)
        return handed

    def handle(self, frames: Sequence[bytes]) -> list[bytes]:
        """The reply parts to one request (server thread; also called directly by tests)."""
        self.requests += 1
        self._last_request = time.monotonic()
        self._watched = True
        try:
            header = RequestHeader.decode(bytes(frames[0]))
        except ProtocolError:
            return error_reply("wrong request header")
        handed = self._drain()
        head = reply_header(header, self.uuid)
        kind = header.request_type
        if kind == RequestType.FULLTREE:
            return [head, self._xml]
        if kind == RequestType.STATUS:
            self._shown = handed
            return [head, self._book.buffer()]
        if kind == RequestType.BLACKBOARD:
            if len(frames) != 2:
                return error_reply("must be 2 parts message")
            return [head, blackboard_dump(bytes(frames[1]).decode("utf-8", "replace"), self.tree.scopes)]
        if kind == RequestType.TOGGLE_RECORDING:
            if len(frames) != 2:
                return error_reply("must be 2 parts message")
            command = bytes(frames[1])
            if command == b"start":
                return [head, str(self._book.start_recording(self._t_last)).encode("ascii")]
            if command == b"stop":
                self._book.stop_recording()
            return [head]
        if kind == RequestType.GET_TRANSITIONS:
            return [head, self._book.take_transitions()]
        if kind == RequestType.HOOKS_DUMP:
            return [head, b"[]"]
        if kind in (RequestType.REMOVE_ALL_HOOKS, RequestType.DISABLE_ALL_HOOKS):
            return [head]
        if kind in (RequestType.HOOK_INSERT, RequestType.HOOK_REMOVE, RequestType.BREAKPOINT_UNLOCK):
            return error_reply(_HOOKS_REFUSED.format(letter=chr(kind)))
        return error_reply("Request not recognized")
