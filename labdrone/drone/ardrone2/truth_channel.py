"""The emulator's ground truth over a loopback side channel: a port the real AR.Drone 2.0 does not have.

`ArDroneEmulator` flies the simulator behind the drone's protocol, so a flight against it has a
ground truth (where the drone really was, 5 ms apart) that no packet of the protocol carries.
`TruthServer` serves it on one TCP port (``python -m labdrone.drone.ardrone2.emulator`` opens it
at ``port_base + TRUTH_PORT_OFFSET``: 15558 for ``--port-base 15554``; ``--truth-port 0`` closes
it); `fetch_truth` reads it into an `EmulatorTruth` on the caller's clock, which
``labdrone run --drone ardrone`` scores like the simulator's own truth (centring, landing error:
``labdrone.executive.mission_record.summarise``). Emulator only: a real drone answers nothing
here, and `truth_address_from_environment` looks for it only on a loopback host (or where
``LABDRONE_EMULATOR_TRUTH`` says).

Wire format (one request per connection): the client sends ``TIME\\n`` or ``TRUTH\\n``; the
server answers with a little-endian u64 byte count and that many bytes: for TIME one float64,
the emulator's time (s); for TRUTH an ``.npz`` (``numpy.savez``, no pickles) with ``now`` (the
emulator's time when it was taken), ``t`` (N,) s, ``states`` (N, 10) (x, y, z, vx, vy, vz world
m and m/s, roll, pitch, yaw, yaw_rate rad and rad/s: `GroundTruth.states`) and
``control_states`` (N,) int8 (``int(ControlState)``).

The clocks: the emulator's time counts from its start, the caller's from its own; `fetch_truth`
measures their offset by a few TIME round trips (the one with the shortest round trip, error
below half of it: < 1 ms on loopback) and shifts ``t`` by it.
"""

from __future__ import annotations

import io
import ipaddress
import math
import os
import socket
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import ControlState

from .tcp_server import TcpServer

__all__ = ["TRUTH_PORT_OFFSET", "EmulatorTruth", "TruthServer", "fetch_truth", "truth_address_from_environment"]

TRUTH_PORT_OFFSET = 4
"""The truth port is the navdata port + 4 (5558 beside the drone's 5554..5556; no AR.Drone port)."""

_LENGTH = struct.Struct("<Q")
_MAX_BYTES = 1 << 30


@dataclass(frozen=True, eq=False)
class EmulatorTruth:
    """The emulated drone's true states, on the reader's clock (what `GroundTruth` offers the
    flight record: ``t``, ``states``, ``control_states``, ``as_arrays``).

    Attributes
    ----------
    t : ndarray (N,)
        Times (s) on the reader's clock.
    states : ndarray (N, 10)
        x, y, z, vx, vy, vz (world, m, m/s), roll, pitch, yaw, yaw_rate (rad, rad/s).
    control_state_codes : ndarray (N,) int8
        ``int(ControlState)`` of each state.
    clock_offset_s : float
        Reader's time minus emulator's time (s).
    offset_uncertainty_s : float
        Half the shortest TIME round trip (s): bound on the offset's error.
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    control_state_codes: NDArray[np.int8]
    clock_offset_s: float
    offset_uncertainty_s: float

    def __len__(self) -> int:
        return len(self.t)

    @property
    def control_states(self) -> list[ControlState]:
        return [ControlState(int(c)) for c in self.control_state_codes]

    def as_arrays(self) -> dict[str, NDArray]:
        """The columns for ``truth.npz`` of a flight record (the names `GroundTruth.as_arrays` uses)."""
        return {"t": self.t, "state": self.states, "control_state": self.control_state_codes.astype(np.int16),
                "clock_offset_s": np.array(self.clock_offset_s)}


class TruthServer(TcpServer):
    """Serve ``source()`` -> (emulator time s, t (N,), states (N, 10), control states (N,)) and
    ``now()`` on TCP ``host:port`` (0: a free port, read `port` after `start`) until `close`."""

    def __init__(self, source: Callable[[], tuple[float, NDArray, NDArray, NDArray]], now: Callable[[], float], *,
                 host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(host=host, port=port, thread_name="ardrone-emulator-truth", backlog=4)
        self._source, self._now = source, now
        self.requests = 0

    def _handle(self, conn: socket.socket) -> None:
        request = _read_line(conn)
        self.requests += 1
        if request == b"TIME":
            payload = struct.pack("<d", self._now())
        elif request == b"TRUTH":
            now, t, states, codes = self._source()
            buf = io.BytesIO()
            np.savez(buf, now=np.float64(now), t=np.asarray(t, dtype=np.float64),
                     states=np.asarray(states, dtype=np.float64), control_states=np.asarray(codes, dtype=np.int8))
            payload = buf.getvalue()
        else:
            return
        conn.sendall(_LENGTH.pack(len(payload)) + payload)


def _read_line(conn: socket.socket) -> bytes:
    data = b""
    while not data.endswith(b"\n") and len(data) < 64:
        chunk = conn.recv(64)
        if not chunk:
            break
        data += chunk
    return data.strip()


def _request(address: tuple[str, int], what: bytes, timeout_s: float) -> bytes:
    with socket.create_connection(address, timeout=timeout_s) as conn:
        conn.sendall(what + b"\n")
        head = _recv_exactly(conn, _LENGTH.size)
        (n,) = _LENGTH.unpack(head)
        if n > _MAX_BYTES:
            raise OSError(f"emulator truth at {address[0]}:{address[1]}: answer of {n} bytes is too large")
        return _recv_exactly(conn, n)


def _recv_exactly(conn: socket.socket, n: int) -> bytes:
    parts, got = [], 0
    while got < n:
        chunk = conn.recv(min(n - got, 1 << 20))
        if not chunk:
            raise OSError(f"emulator truth: connection closed after {got} of {n} bytes")
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def fetch_truth(address: tuple[str, int], *, now: Callable[[], float], pings: int = 5,
                timeout_s: float = 2.0) -> EmulatorTruth:
    """The emulator's truth at ``address`` with its times on the clock ``now`` (s).

    Raises ``OSError`` when nothing answers there (a real drone, no emulator, the port closed).
    """
    best_rtt, offset = math.inf, math.nan
    for _ in range(max(1, pings)):
        t_send = now()
        (emu_now,) = struct.unpack("<d", _request(address, b"TIME", timeout_s))
        t_back = now()
        if t_back - t_send < best_rtt:
            best_rtt, offset = t_back - t_send, 0.5 * (t_send + t_back) - emu_now
    with np.load(io.BytesIO(_request(address, b"TRUTH", timeout_s)), allow_pickle=False) as z:
        t, states, codes = z["t"], z["states"], z["control_states"]
    if states.ndim != 2 or states.shape != (len(t), 10) or codes.shape != t.shape:
        raise OSError(f"emulator truth at {address[0]}:{address[1]}: expected t (N,), states (N, 10), "
                      f"control_states (N,); got {t.shape}, {states.shape}, {codes.shape}")
    return EmulatorTruth(t=t + offset, states=states, control_state_codes=codes.astype(np.int8),
                         clock_offset_s=float(offset), offset_uncertainty_s=0.5 * best_rtt)


def truth_address_from_environment(environ: Mapping[str, str] | None = None, *,
                                   host: str | None = None) -> tuple[str, int] | None:
    """Where an emulator's truth would be: ``LABDRONE_EMULATOR_TRUTH`` (``HOST:PORT``; ``off``:
    nowhere), else, when the drone's host (``host``, e.g. ``labdrone run --drone ardrone:HOST``'s;
    None: ``LABDRONE_ARDRONE_HOST``) is a loopback address, that host at the navdata port
    (``LABDRONE_ARDRONE_PORT_BASE``, default 5554) + `TRUTH_PORT_OFFSET`; else None (a real drone
    is never on loopback). Raises ``ValueError`` on a malformed value."""
    env = os.environ if environ is None else environ
    given = env.get("LABDRONE_EMULATOR_TRUTH", "").strip()
    if given.lower() == "off":
        return None
    if given:
        host, sep, port = given.rpartition(":")
        if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise ValueError(f"LABDRONE_EMULATOR_TRUTH: expected HOST:PORT (or off); got {given!r}")
        return host, int(port)
    if host is None:
        host = env.get("LABDRONE_ARDRONE_HOST", "").strip()
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        return None
    base = env.get("LABDRONE_ARDRONE_PORT_BASE", "").strip() or "5554"
    if not base.isdigit() or not 1 <= int(base) + TRUTH_PORT_OFFSET <= 65535:
        raise ValueError(f"LABDRONE_ARDRONE_PORT_BASE: expected an integer port; got {base!r}")
    return host, int(base) + TRUTH_PORT_OFFSET
