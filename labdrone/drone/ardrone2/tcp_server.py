"""`TcpServer`: a TCP listener served by one daemon thread, one connection at a time.

The emulator's auxiliary ports (the FTP responder of TCP 5551, `ftp_responder.FtpResponder`; the
ground-truth side channel, `truth_channel.TruthServer`) answer a few short requests each. This
holds what they share: bind (on a free port if asked and the port is taken), accept with a short
timeout so `close` is seen within 50 ms, a per-connection timeout, and a stop that joins the
thread. A subclass says what a connection gets in `_handle`; an ``OSError`` there (the peer went
away, a timeout) ends that connection only.
"""

from __future__ import annotations

import socket
import threading
from typing import Self

__all__ = ["TcpServer", "CONNECTION_TIMEOUT_S"]

CONNECTION_TIMEOUT_S = 5.0
"""Socket timeout of a served connection (s): a silent peer is dropped after it."""

_ACCEPT_POLL_S = 0.05


class TcpServer:
    """Serve connections on TCP ``host:port`` (0: a free port) until `close`.

    Attributes
    ----------
    port : int
        The bound port (after `start`).
    """

    def __init__(self, *, host: str, port: int, thread_name: str, backlog: int = 1) -> None:
        self._host, self.port = host, port
        self._thread_name = thread_name
        self._backlog = backlog
        self._stop = threading.Event()
        self._listener: socket.socket | None = None
        self._thread: threading.Thread | None = None

    def start(self, *, any_port_if_taken: bool = False) -> Self:
        """Bind the port (or, if it is taken and ``any_port_if_taken``, a free one) and serve in a
        daemon thread."""
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((self._host, self.port))
        except OSError:
            if not any_port_if_taken:
                self._listener.close()
                raise
            self._listener.bind((self._host, 0))
        self._listener.listen(self._backlog)
        self._listener.settimeout(_ACCEPT_POLL_S)
        self.port = self._listener.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name=self._thread_name, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()  # type: ignore[union-attr]
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            with conn:
                conn.settimeout(CONNECTION_TIMEOUT_S)
                try:
                    self._handle(conn)
                except OSError:
                    pass

    def _handle(self, conn: socket.socket) -> None:
        """Serve one connection (closed afterwards)."""
        raise NotImplementedError
