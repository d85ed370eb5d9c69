"""The lab server's end of the interventions: one JSON object a line to a file or a socket.

The lab description names it (``[interventions] server``, `labdrone.lab.interventions.
LabServerTarget`): a JSON-lines file (appended to, flushed each line, for a server that tails
it), ``udp://HOST:PORT`` (one datagram a line) or ``tcp://HOST:PORT`` (a stream of lines, the
connection opened at the first line and re-tried at most every ``retry_s``). Each line is an
object with ``"type"`` (``"intervention"``, ``"teacher_call"``), the mission time ``"t"`` (s)
and the event's fields.

Sending never raises into the flight loop: a socket that refuses or a disk that fills counts in
``errors`` and keeps the last message in ``last_error`` (the flight record reports it).
"""

from __future__ import annotations

import json
import math
import socket
from typing import Any, TextIO

from labdrone.lab.interventions import LabServerTarget

__all__ = ["LabServerSink", "open_lab_server"]


class LabServerSink:
    """Writes events as JSON lines to a `LabServerTarget` (module docstring).

    Parameters
    ----------
    target : LabServerTarget
    retry_s : float
        Shortest time (s, on the caller's clock) between two TCP connection attempts.
    """

    def __init__(self, target: LabServerTarget, *, retry_s: float = 2.0) -> None:
        self.target = target
        self.retry_s = float(retry_s)
        self.sent = 0
        self.errors = 0
        self.last_error = ""
        self._file: TextIO | None = None
        self._sock: socket.socket | None = None
        self._t_connect = -math.inf
        if target.kind == "file":
            assert target.path is not None
            target.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(target.path, "a", encoding="utf-8")
        elif target.kind == "udp":
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, t: float, kind: str, fields: dict[str, Any]) -> bool:
        """One line ``{"type": kind, "t": t, **fields}``; whether it went out."""
        line = json.dumps({"type": kind, "t": round(float(t), 3), **fields}, default=float) + "\n"
        try:
            if self._file is not None:
                self._file.write(line)
                self._file.flush()
            elif self.target.kind == "udp":
                assert self._sock is not None
                self._sock.sendto(line.encode("utf-8"), (self.target.host, self.target.port))
            else:
                if self._sock is None:
                    if t - self._t_connect < self.retry_s:
                        raise OSError(f"not connected to {self.target.describe()} (retry in {self.retry_s:.0f} s)")
                    self._t_connect = t
                    self._sock = socket.create_connection((self.target.host, self.target.port), timeout=0.5)
                try:
                    self._sock.sendall(line.encode("utf-8"))
                except OSError:
                    self._sock.close()
                    self._sock = None
                    raise
        except (OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = f"{self.target.describe()}: {exc}"
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def open_lab_server(target: LabServerTarget | None) -> LabServerSink | None:
    """The sink of ``target`` (None: the lab names no server). OSError if the file cannot be opened."""
    return None if target is None else LabServerSink(target)
