"""Recording every MAVLink packet sent and received as a ``.tlog`` that ``mavlogdump.py`` reads.

Format (pymavlink, QGC, MAVProxy): repeated ``[8-byte big-endian µs UNIX time][raw packet]``.
The stamp is a UNIX time by definition of the format. The bridge stamps with the flight's own
clock (`FlightTime`: the executive clock anchored at the UNIX time the bridge started), so a
simulated flight that runs faster than real time still spans its own duration in ``mavlogdump``
and the packets line up with the flight record's times; on the real drone (wall clock) the two
are the same. It is never used for any decision.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO, Callable, Protocol

__all__ = ["FlightTime", "TlogWriter"]


_STAMP = struct.Struct(">Q")


class Clock(Protocol):
    """The executive clock (simulated or monotonic wall time)."""

    def now(self) -> float:
        """Current time (s)."""


class FlightTime:
    """The flight's clock as UNIX time (s): ``epoch + (clock.now() - t0)``, where ``t0`` and
    ``epoch`` are the clock's time and the UNIX time when this object was made.

    Callable from any thread (a float read of the clock); never decreases while the clock does not.

    Parameters
    ----------
    clock : object with ``now() -> float``
        The executive clock (s): simulated or monotonic wall time.
    wall_time : callable () -> float
        UNIX time (s), read once for the anchor.
    """

    def __init__(self, clock: "Clock", *, wall_time: Callable[[], float] = time.time) -> None:
        self._clock = clock
        self._t0 = float(clock.now())
        self.epoch = float(wall_time())

    def __call__(self) -> float:
        return self.epoch + (self._clock.now() - self._t0)


class TlogWriter:
    """Append-only, thread-safe (the reader thread logs received packets, the tick thread sent ones).

    Parameters
    ----------
    path : str or Path
        File to create (truncated if it exists).
    wall_time : callable () -> float, optional
        The stamp of each packet, UNIX time in s: ``time.time`` by default; the bridge hands in a
        `FlightTime`.
    flush_every : int
        Flush the OS buffer every so many packets (a crash loses at most that many).
    """

    def __init__(self, path: str | Path, *, wall_time: Callable[[], float] = time.time, flush_every: int = 200) -> None:
        self.path = Path(path)
        self._wall_time = wall_time
        self._lock = threading.Lock()
        self._file: BinaryIO | None = open(self.path, "wb")
        self._flush_every = max(1, int(flush_every))
        self._since_flush = 0
        self.packets = 0

    def write(self, packet: bytes, *, unix_time: float | None = None) -> None:
        """Record one raw MAVLink packet, stamped now (or at ``unix_time``, s)."""
        t = self._wall_time() if unix_time is None else unix_time
        record = _STAMP.pack(max(0, int(t * 1e6))) + bytes(packet)
        with self._lock:
            if self._file is None:
                return
            self._file.write(record)
            self.packets += 1
            self._since_flush += 1
            if self._since_flush >= self._flush_every:
                self._file.flush()
                self._since_flush = 0

    def close(self) -> None:
        """Flush and close; later writes are ignored."""
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None
