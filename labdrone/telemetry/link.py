"""The MAVLink byte link: sockets, a reader thread, parsing, signing checks, counters.

The reader thread owns the receive side (sockets' reads, one pymavlink parser per stream) and
hands decoded messages to the tick thread through a bounded queue; the tick thread owns the send
side (`Link.send`, non-blocking). Nothing here interprets messages: that is `bridge`'s job.

Endpoints (``--mavlink URL``): ``udpout:HOST:PORT`` (send to a ground station, default
``udpout:127.0.0.1:14550``; replies come back to our source port), ``udpin:HOST:PORT`` (listen;
send to every peer heard), ``tcpin:HOST:PORT`` (listen; every accepted client). Binding or sending
to a non-loopback address is refused unless ``allow_remote=True``.

Robustness: each UDP datagram is parsed on its own, so garbage, truncated frames or oversized
datagrams cost only themselves; every such event is counted in `LinkStats`. A datagram that does
not start with a MAVLink magic byte is refused before the parser sees it (a ground station puts a
frame at the start of every datagram). Parsing is budgeted per peer (`PeerBudget`): a peer that
sends more datagrams than any ground station does has the excess dropped unparsed, so a flood
costs the reader thread a ``recvfrom`` per datagram, not a parse, and cannot starve the tick
thread of the interpreter; the other peers keep their own budgets. A TCP client has a byte budget
(`StreamBudget`): over it, its socket is not read until the budget refills, so its bytes wait in
the kernel and TCP's flow control slows the sender (nothing it sent is lost, only delayed); at most
``max_tcp_clients`` are served at once, the next connection is closed at once (counted).
"""

from __future__ import annotations

import ipaddress
import os
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import development as mavlink2

from labdrone.telemetry.framing import Framer
from labdrone.telemetry.tlog import TlogWriter

__all__ = ["Endpoint", "LinkStats", "Link", "PeerBudget", "StreamBudget", "parse_endpoint", "load_signing_key", "SIGNING_EPOCH"]

SIGNING_EPOCH = 1420070400  # 2015-01-01 UTC: MAVLink 2 signing timestamps count 10 µs from it


@dataclass(frozen=True)
class Endpoint:
    """A parsed link URL."""

    kind: str  # "udpout", "udpin", "tcpin"
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(url: str, *, allow_remote: bool = False) -> Endpoint:
    """Parse ``udpout:|udpin:|tcpin:HOST:PORT``; non-loopback hosts need ``allow_remote``."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "tcpin"):
        raise ValueError(f"MAVLink endpoint: expected udpout:|udpin:|tcpin:HOST:PORT; got {url!r}")
    kind, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"MAVLink endpoint {url!r}: port must be an integer; got {port_s!r}") from None
    if not 0 < port < 65536 and not (port == 0 and kind != "udpout"):
        raise ValueError(f"MAVLink endpoint {url!r}: port must be in 1..65535; got {port}")
    try:
        address = ipaddress.ip_address(socket.gethostbyname(host))
    except (OSError, ValueError) as exc:
        raise ValueError(f"MAVLink endpoint {url!r}: cannot resolve host {host!r} ({exc})") from None
    if not address.is_loopback and not allow_remote:
        raise ValueError(
            f"MAVLink endpoint {url!r}: {host} is not a loopback address; pass allow_remote=True "
            "(--mavlink-remote) to expose the vehicle beyond this machine"
        )
    return Endpoint(kind, str(address), port)


def load_signing_key(*, path: str | None = None, env: str = "LABDRONE_MAVLINK_KEY") -> bytes | None:
    """The 32-byte signing key from a file (raw 32 bytes or 64 hex chars) or ``$env`` (64 hex chars).

    Returns None when neither is given. MAVProxy's ``signing setup PASS`` uses sha256(PASS): give
    ``hashlib.sha256(PASS.encode()).hexdigest()`` here for the same key.
    """
    if path is not None:
        with open(path, "rb") as f:
            raw = f.read()
        if len(raw) == 32:
            return raw  # a binary key: taken as is (stripping could eat a 0x0a or 0x20 byte)
        text, where = raw.strip(), path
    elif os.environ.get(env):
        text, where = os.environ[env].strip().encode(), f"${env}"
    else:
        return None
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise ValueError(f"signing key from {where}: expected 32 raw bytes or 64 hex characters; got {len(text)} bytes")
    return key


@dataclass(frozen=True)
class LinkStats:
    """Counters since the link opened (a copy; read with `Link.stats`)."""

    rx_packets: int = 0  # valid messages handed to the bridge
    rx_bad: int = 0  # garbage runs, CRC/length errors
    rx_truncated: int = 0  # datagrams ending in an incomplete frame
    rx_oversized: int = 0  # datagrams larger than max_datagram_bytes, dropped unparsed
    rx_unknown: int = 0  # well-formed frames of message ids we do not know
    rx_unsigned_refused: int = 0  # unsigned (or badly signed) frames refused in signed mode
    rx_queue_dropped: int = 0  # messages dropped because the tick thread fell behind
    rx_not_mavlink: int = 0  # datagrams not starting with a MAVLink magic byte, dropped unparsed
    rx_over_budget: int = 0  # datagrams over their peer's parse budget, dropped unparsed
    rx_tcp_throttled: int = 0  # times a TCP client was left unread until its byte budget refilled
    rx_tcp_refused: int = 0  # TCP connections closed at once: max_tcp_clients were connected
    tx_packets: int = 0  # MAVLink frames sent
    tx_errors: int = 0  # datagrams/segments the OS refused (no peer listening, buffer full)


class PeerBudget:
    """Token buckets of datagrams per UDP peer: ``rate`` per second sustained, ``burst`` at once.

    A ground station sends ~1 heartbeat/s, a few commands, and bursts of parameter requests when
    it connects (QGroundControl, MAVProxy: tens to a few hundred); the default 500/s with a burst
    of 1000 leaves it an order of magnitude of margin, while a flood of 20 000/s from one peer
    costs the parser 500/s (the ~30 % of its datagrams that are valid still arrive by the hundred
    per second). At most ``max_peers`` peers are tracked: the one heard longest ago is forgotten
    (it starts again with a full bucket), so a flood from spoofed ports cannot grow the table;
    such a flood meets the shared bucket instead (``total_rate``, bursts of twice that), which
    bounds the parse work whatever the number of peers, at the price of the ground station's
    datagrams then competing with the flood's.
    """

    def __init__(self, *, rate: float = 500.0, burst: float = 1000.0, total_rate: float = 2000.0,
                 max_peers: int = 64, clock: Callable[[], float] = time.monotonic) -> None:
        if not (rate > 0.0 and burst >= 1.0 and total_rate >= rate and max_peers >= 1):
            raise ValueError("PeerBudget: expected rate > 0, burst >= 1, total_rate >= rate, max_peers >= 1; "
                             f"got {rate}, {burst}, {total_rate}, {max_peers}")
        self.rate, self.burst, self.max_peers = float(rate), float(burst), int(max_peers)
        self.total_rate = float(total_rate)
        self._clock = clock
        self._buckets: dict[object, list[float]] = {}  # peer -> [tokens, time of the last refill]; insertion = LRU
        self._total = [2.0 * self.total_rate, clock()]

    @staticmethod
    def _refill(bucket: list[float], now: float, rate: float, cap: float) -> None:
        bucket[0] = min(cap, bucket[0] + (now - bucket[1]) * rate)
        bucket[1] = now

    def take(self, peer: object) -> bool:
        """True if ``peer`` may have one more datagram parsed now (and counts it)."""
        now = self._clock()
        bucket = self._buckets.pop(peer, None)  # re-inserted below: the newest peer goes last
        if bucket is None:
            if len(self._buckets) >= self.max_peers:
                del self._buckets[next(iter(self._buckets))]
            bucket = [self.burst, now]
        else:
            self._refill(bucket, now, self.rate, self.burst)
        self._buckets[peer] = bucket
        total = self._total
        self._refill(total, now, self.total_rate, 2.0 * self.total_rate)
        if bucket[0] < 1.0 or total[0] < 1.0:
            return False
        bucket[0] -= 1.0
        total[0] -= 1.0
        return True


class StreamBudget:
    """Token buckets of bytes per TCP client: ``rate`` bytes/s sustained, ``burst`` at once.

    A ground station's heaviest traffic is a parameter or mission download at connection: a few
    hundred frames of at most 280 bytes in a second or two; the default 128 KiB/s with a burst of
    256 KiB is about 500 full frames a second, the UDP peers' datagram budget. A client whose
    `allowance` is below `MIN_READ` bytes is not read until ``wait_s`` has passed.
    """

    MIN_READ = 4096  # bytes: a client is read when at least this much of its budget is left

    def __init__(self, *, rate: float = 131072.0, burst: float = 262144.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (rate > 0.0 and burst >= self.MIN_READ):
            raise ValueError(f"StreamBudget: expected rate > 0 and burst >= {self.MIN_READ} bytes; got {rate}, {burst}")
        self.rate, self.burst = float(rate), float(burst)
        self._clock = clock
        self._buckets: dict[object, list[float]] = {}  # client -> [bytes, time of the last refill]

    def allowance(self, client: object) -> int:
        """The bytes ``client`` may have read now (below `MIN_READ`: leave it unread)."""
        now = self._clock()
        bucket = self._buckets.setdefault(client, [self.burst, now])
        PeerBudget._refill(bucket, now, self.rate, self.burst)
        return int(bucket[0])

    def charge(self, client: object, n: int) -> None:
        """Count ``n`` bytes read from ``client``."""
        self._buckets[client][0] -= n

    def wait_s(self, client: object) -> float:
        """Seconds until ``client`` may have `MIN_READ` bytes read again (0 if it may now)."""
        bucket = self._buckets.get(client)
        if bucket is None:
            return 0.0
        return max(0.0, (self.MIN_READ - bucket[0]) / self.rate - (self._clock() - bucket[1]))

    def forget(self, client: object) -> None:
        self._buckets.pop(client, None)


_MAGICS = (mavlink2.PROTOCOL_MARKER_V1, mavlink2.PROTOCOL_MARKER_V2)


class _Counters:
    def __init__(self) -> None:
        self.values = {name: 0 for name in LinkStats.__dataclass_fields__}

    def add(self, name: str, n: int = 1) -> None:
        self.values[name] += n


class Link:
    """Sockets + reader thread + parser. `send` from the tick thread; `receive` drains the queue.

    Parameters
    ----------
    endpoint : Endpoint
        Where to talk.
    source_system, source_component : int
        Our MAVLink identity (1, 1).
    signing_key : bytes or None
        32-byte key: outgoing frames are signed and unsigned incoming frames refused.
    tlog : TlogWriter or None
        Records every valid frame sent and received, stamped by its own clock.
    wall_time : callable () -> float
        UNIX time (s), for signing timestamps only.
    max_datagram_bytes : int
        Larger datagrams are dropped (and counted) without parsing.
    queue_size : int
        Bound of the hand-over queue; the oldest messages are dropped when full.
    budget : PeerBudget or None
        Parse budget of each UDP peer (default `PeerBudget()`: 500 datagrams/s, bursts of 1000).
    stream_budget : StreamBudget or None
        Read budget of each TCP client (default `StreamBudget()`: 128 KiB/s, bursts of 256 KiB).
    max_tcp_clients : int
        TCP clients served at once (``tcpin``); a further connection is closed at once.
    """

    def __init__(
        self,
        endpoint: Endpoint,
        *,
        source_system: int = 1,
        source_component: int = 1,
        signing_key: bytes | None = None,
        tlog: TlogWriter | None = None,
        wall_time: Callable[[], float] = time.time,
        max_datagram_bytes: int = 4096,
        queue_size: int = 2000,
        budget: PeerBudget | None = None,
        stream_budget: StreamBudget | None = None,
        max_tcp_clients: int = 8,
    ) -> None:
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"Link.signing_key: expected 32 bytes; got {len(signing_key)}")
        self.endpoint = endpoint
        self._tlog = tlog
        self._wall_time = wall_time
        self._max_datagram = int(max_datagram_bytes)
        self._budget = budget if budget is not None else PeerBudget()
        self._stream_budget = stream_budget if stream_budget is not None else StreamBudget()
        self._max_tcp_clients = int(max_tcp_clients)
        self._throttled: set[socket.socket] = set()  # TCP clients left unread until their budget refills
        self._signed = signing_key is not None
        self._counters = _Counters()
        # deque append/popleft are atomic: the hand-over needs no lock, and an empty check is cheap
        # (the tick thread looks every tick). maxlen drops the oldest when the tick falls behind.
        self._inbox: deque = deque(maxlen=int(queue_size))
        self._stop = threading.Event()
        self._peers_lock = threading.Lock()
        self._udp_peers: list[tuple[str, int]] = []
        self._tcp_clients: dict[socket.socket, mavlink2.MAVLink] = {}
        self._listen: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._open_sockets()
        # The reader blocks in select() with no timeout (an idle link costs no wake-ups); a byte
        # on this pair wakes it when its socket set changes from the tick thread, or to stop.
        self._wake_rx, self._wake_tx = socket.socketpair()
        self._wake_rx.setblocking(False)
        self._wake_tx.setblocking(False)

        self._out = bytearray()  # frames packed this tick, written by flush()
        self._max_out = 1400  # bytes per datagram: below the Ethernet MTU, so never IP-fragmented
        # Encodes messages and holds the sender state (seq, signing) `Framer` advances.
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = self._signing_now()
        self._framer = Framer(self.mav)
        self._udp_parser = self._new_parser(signing_key)
        self._key = signing_key
        self._thread = threading.Thread(target=self._run, name=f"mavlink-reader {endpoint.url}", daemon=True)
        self._thread.start()

    # -- setup ------------------------------------------------------------------------------
    def _signing_now(self) -> int:
        return int(max(0.0, self._wall_time() - SIGNING_EPOCH) * 1e5)

    def _new_parser(self, key: bytes | None) -> mavlink2.MAVLink:
        parser = mavlink2.MAVLink(None, srcSystem=0, srcComponent=0)
        parser.robust_parsing = True
        if key is not None:
            parser.signing.secret_key = key
            parser.signing.timestamp = self._signing_now()  # refuse replays older than a minute

            def refuse_unsigned(_mav: object, _msg_id: int) -> bool:
                self._counters.add("rx_unsigned_refused")
                return False

            parser.signing.allow_unsigned_callback = refuse_unsigned
        return parser

    def _open_sockets(self) -> None:
        ep = self.endpoint
        if ep.kind in ("udpout", "udpin"):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if ep.kind == "udpin":
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((ep.host, ep.port))
            else:
                # Bind the source side to loopback too when talking to loopback.
                s.bind(("127.0.0.1" if ipaddress.ip_address(ep.host).is_loopback else "0.0.0.0", 0))
                self._udp_peers.append((ep.host, ep.port))
            s.setblocking(False)
            self._udp = s
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((ep.host, ep.port))
            s.listen(4)
            s.setblocking(False)
            self._listen = s

    @property
    def local_port(self) -> int:
        """The bound port (useful with port 0 in tests)."""
        sock = self._udp if self._udp is not None else self._listen
        return int(sock.getsockname()[1]) if sock is not None else 0

    # -- send (tick thread) -----------------------------------------------------------------
    def _write(self, buf: bytes) -> None:
        with self._peers_lock:
            if self._udp is not None:
                for peer in self._udp_peers:
                    try:
                        self._udp.sendto(buf, peer)
                    except OSError:  # ECONNREFUSED after ICMP, EAGAIN when the buffer is full
                        self._counters.add("tx_errors")
            for client in list(self._tcp_clients):
                try:
                    sent = client.send(buf)
                    if sent != len(buf):  # a half-written frame would corrupt the stream
                        raise OSError("short write")
                except OSError:
                    self._counters.add("tx_errors")
                    self._drop_client(client)
                    self._wake()  # the reader must stop selecting on the closed socket

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        """Pack (sign if configured) and record in the tlog; goes out at the next `flush`.

        Frames of one tick share datagrams (up to 1400 bytes): MAVLink parsers read any number of
        frames per datagram, and one ``sendto`` per tick instead of one per message is most of
        the telemetry's CPU cost (benchmarks/bench_telemetry.py). `Framer` packs, checksums
        and signs the frame and advances the sequence number as ``MAVLink.send`` would.
        """
        buf = self._framer.frame(msg)
        if self._out and len(self._out) + len(buf) > self._max_out:
            self.flush()
        self._out += buf
        self._counters.values["tx_packets"] += 1
        if self._tlog is not None:
            self._tlog.write(buf)

    def flush(self) -> None:
        """Write the frames packed since the last flush to every peer. Never blocks."""
        if self._out:
            buf, self._out = bytes(self._out), bytearray()
            self._write(buf)

    # -- receive (reader thread) ------------------------------------------------------------
    def _drop_client(self, client: socket.socket) -> None:
        self._tcp_clients.pop(client, None)
        self._throttled.discard(client)
        self._stream_budget.forget(client)
        try:
            client.close()
        except OSError:
            pass

    def _hand_over(self, msgs: list, peer: tuple[str, int] | None) -> None:
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                reason = str(getattr(m, "reason", ""))
                if reason == "Invalid signature":
                    continue  # counted by the refuse_unsigned callback
                self._counters.add("rx_bad")
                continue
            if isinstance(m, mavlink2.MAVLink_unknown):
                self._counters.add("rx_unknown")
                continue
            if self._tlog is not None:
                self._tlog.write(m.get_msgbuf())  # stamped by the tlog's clock, as sent packets are
            if len(self._inbox) == self._inbox.maxlen:
                self._counters.add("rx_queue_dropped")
            self._inbox.append(m)
            self._counters.add("rx_packets")
        if peer is not None and msgs and self.endpoint.kind == "udpin":
            with self._peers_lock:
                if peer not in self._udp_peers:
                    self._udp_peers.append(peer)
                    del self._udp_peers[:-8]  # keep the 8 most recent ground stations

    def _parse_datagram(self, data: bytes, peer: tuple[str, int]) -> None:
        if len(data) > self._max_datagram:
            self._counters.add("rx_oversized")
            return
        if not data or data[0] not in _MAGICS:
            self._counters.add("rx_not_mavlink")
            return
        if not self._budget.take(peer):
            self._counters.add("rx_over_budget")
            return
        parser = self._udp_parser
        msgs = parser.parse_buffer(data) or []
        if parser.buf_len() > 0:
            # An incomplete frame at the end of a datagram never completes: UDP frames do not
            # span datagrams. Reset so it cannot swallow the start of the next datagram.
            self._counters.add("rx_truncated")
            self._reset_parser(parser)
        self._hand_over(msgs, peer)

    @staticmethod
    def _reset_parser(parser: mavlink2.MAVLink) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _wake(self) -> None:
        """Make the reader's select() return (its socket set changed, or it should stop)."""
        try:
            self._wake_tx.send(b"\0")
        except OSError:  # buffer full: a wake-up is pending anyway; closed: nothing to wake
            pass

    def _run(self) -> None:
        wake = self._wake_rx
        while not self._stop.is_set():
            with self._peers_lock:
                timeout = self._release_throttled()
                readers = [s for s in (self._udp, self._listen) if s is not None]
                readers += [c for c in self._tcp_clients if c not in self._throttled]
            readers.append(wake)
            try:
                # Blocks until a datagram, a client or a wake-up: no periodic wake-ups when idle
                # (a timeout only while a TCP client waits for its budget).
                ready, _, _ = (select.select(readers, [], []) if timeout is None
                               else select.select(readers, [], [], timeout))
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            for sock in ready:
                if sock is wake:
                    try:
                        while wake.recv(4096):
                            pass
                    except OSError:  # drained (EAGAIN)
                        pass
                    continue
                try:
                    self._service(sock)
                except OSError:
                    if sock in self._tcp_clients:
                        with self._peers_lock:
                            self._drop_client(sock)
                except Exception:  # noqa: BLE001  (a parser bug on hostile input must not kill the link)
                    self._counters.add("rx_bad")
                    # Reset the parser of the socket that failed (a TCP client has its own): its
                    # stream resynchronises on the next frame's magic byte; the others are untouched.
                    with self._peers_lock:
                        parser = self._tcp_clients.get(sock) if sock is not self._udp else self._udp_parser
                    if parser is not None:
                        self._reset_parser(parser)

    def _release_throttled(self) -> float | None:
        """Read again the throttled TCP clients whose budget refilled; the seconds until the next
        one may be (None: none waits)."""
        waits = []
        for client in list(self._throttled):
            wait = self._stream_budget.wait_s(client)
            if wait <= 0.0:
                self._throttled.discard(client)
            else:
                waits.append(wait)
        return min(waits) if waits else None

    def _service(self, sock: socket.socket) -> None:
        if sock is self._udp:
            # Drain a burst, then let select() look again. Each recvfrom releases the interpreter
            # lock, so a flood costs the tick thread lock hand-overs however few datagrams are
            # parsed. It is not paused to batch them: the kernel would then drop the ground
            # station's heartbeats with the flood (6 of 10 lost in a 10 s flood with a 5 ms pause).
            for _ in range(64):
                try:
                    data, peer = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    return
                except ConnectionRefusedError:  # ICMP from an absent udpout peer
                    return
                self._parse_datagram(data, peer)
        elif sock is self._listen:
            client, _ = sock.accept()
            with self._peers_lock:
                if len(self._tcp_clients) >= self._max_tcp_clients:
                    self._counters.add("rx_tcp_refused")
                    client.close()
                    return
                client.setblocking(False)
                self._tcp_clients[client] = self._new_parser(self._key)
        else:
            allowance = self._stream_budget.allowance(sock)
            if allowance < self._stream_budget.MIN_READ:
                with self._peers_lock:
                    self._throttled.add(sock)
                self._counters.add("rx_tcp_throttled")
                return
            # 16 KiB at most per read: ~780 of the smallest frames, fewer than the hand-over
            # queue holds, so one read cannot overflow it.
            data = sock.recv(min(16384, allowance))
            self._stream_budget.charge(sock, len(data))
            if not data:
                with self._peers_lock:
                    self._drop_client(sock)
                return
            parser = self._tcp_clients.get(sock)
            if parser is not None:
                self._hand_over(parser.parse_buffer(data) or [], None)

    # -- tick-thread API --------------------------------------------------------------------
    @property
    def has_input(self) -> bool:
        """Messages are waiting for `receive` (a cheap look, every tick)."""
        return bool(self._inbox)

    def receive(self, *, limit: int = 500) -> list[mavlink2.MAVLink_message]:
        """Up to ``limit`` messages received since the last call (never blocks)."""
        out = []
        inbox = self._inbox
        while inbox and len(out) < limit:
            out.append(inbox.popleft())
        return out

    @property
    def signed(self) -> bool:
        return self._signed

    def stats(self) -> LinkStats:
        return LinkStats(**self._counters.values)

    @property
    def unsigned_refused(self) -> int:
        """`LinkStats.rx_unsigned_refused` without building the whole record (read every tick)."""
        return self._counters.values["rx_unsigned_refused"]

    def close(self) -> None:
        """Stop the reader thread and close the sockets (idempotent)."""
        self._stop.set()
        self._wake()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        with self._peers_lock:
            for client in list(self._tcp_clients):
                self._drop_client(client)
            for s in (self._udp, self._listen):
                if s is not None:
                    s.close()
            self._udp = self._listen = None
        if not self._thread.is_alive():  # else it still selects on the pair: leave it open
            self._wake_rx.close()
            self._wake_tx.close()
