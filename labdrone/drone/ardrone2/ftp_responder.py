"""A read-only FTP responder serving a few in-memory files: the emulator's TCP 5551.

The AR.Drone 2.0 runs an anonymous FTP server on port 5551 whose root holds ``version.txt``
(the firmware version, e.g. ``2.4.8``); ``labdrone check`` reads it. This answers the commands
Python's ``ftplib`` sends for a login and a download (RFC 959: USER, PASS, SYST, TYPE, PWD, CWD,
SIZE, PASV, EPSV, RETR, NLST, QUIT), one control connection at a time. Nothing can be written.
"""

from __future__ import annotations

import socket
from collections.abc import Mapping
from types import MappingProxyType

from .tcp_server import CONNECTION_TIMEOUT_S, TcpServer

__all__ = ["FtpResponder"]


class FtpResponder(TcpServer):
    """Serve ``files`` (name -> content) over FTP at ``host:port`` (0: a free port) until `close`.

    Attributes
    ----------
    port : int
        The bound control port (after `start`).
    sessions : int
        Control connections served.
    """

    def __init__(self, files: Mapping[str, bytes], *, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__(host=host, port=port, thread_name="ardrone-emulator-ftp", backlog=2)
        self._files = MappingProxyType(dict(files))
        self.sessions = 0

    def _handle(self, conn: socket.socket) -> None:
        self.sessions += 1
        reader = conn.makefile("rb")
        data_listener: socket.socket | None = None

        def reply(text: str) -> None:
            conn.sendall(text.encode("ascii") + b"\r\n")

        reply("220 LabDrone AR.Drone 2.0 emulator FTP")
        try:
            while not self._stop.is_set():
                line = reader.readline(1024)
                if not line:
                    return
                verb, _, arg = line.decode("latin-1").strip().partition(" ")
                verb = verb.upper()
                name = arg.strip().lstrip("/")
                if verb == "USER":
                    reply("331 Any password will do")
                elif verb == "PASS":
                    reply("230 Logged in")
                elif verb == "SYST":
                    reply("215 UNIX Type: L8")
                elif verb in ("TYPE", "MODE", "STRU", "NOOP"):
                    reply("200 OK")
                elif verb == "PWD":
                    reply('257 "/"')
                elif verb == "CWD":
                    reply("250 OK" if name in ("", ".") else "550 No such directory")
                elif verb == "SIZE":
                    reply(f"213 {len(self._files[name])}" if name in self._files else "550 No such file")
                elif verb in ("PASV", "EPSV"):
                    if data_listener is not None:
                        data_listener.close()
                    data_listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                    data_listener.bind((conn.getsockname()[0], 0))
                    data_listener.listen(1)
                    data_listener.settimeout(CONNECTION_TIMEOUT_S)
                    host, port = data_listener.getsockname()
                    if verb == "PASV":
                        reply(f"227 Entering Passive Mode ({host.replace('.', ',')},{port >> 8},{port & 0xFF})")
                    else:
                        reply(f"229 Entering Extended Passive Mode (|||{port}|)")
                elif verb in ("RETR", "NLST", "LIST"):
                    if verb == "RETR" and name not in self._files:
                        reply("550 No such file")
                        continue
                    if data_listener is None:
                        reply("425 Use PASV first")
                        continue
                    reply("150 Opening BINARY mode data connection")
                    data, _ = data_listener.accept()
                    with data:
                        if verb == "RETR":
                            data.sendall(self._files[name])
                        else:
                            data.sendall("".join(f"{n}\r\n" for n in sorted(self._files)).encode())
                    data_listener.close()
                    data_listener = None
                    reply("226 Transfer complete")
                elif verb == "QUIT":
                    reply("221 Bye")
                    return
                else:
                    reply("502 Command not implemented")
        finally:
            reader.close()
            if data_listener is not None:
                data_listener.close()
