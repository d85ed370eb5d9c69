"""The ``[interventions]`` section of the lab description: when the student's state calls for help.

Thesis §4.7: "giving hint to the student having difficulties and that has been in confusion state
for a certain amount of time, or changing the difficulty level of the lab with students in
frustration state", and calling the teacher (the drone flies to the teacher's face, §4.7.2). The
thesis gives no figures; these keys set them (`labdrone.estimation.intervention.InterventionPolicy`
applies them to the decided state of eq. 4.21 over time):

```toml
[interventions]
enabled = true              # false: no automatic intervention (the student's own request still calls)
hint_confused_s = 10.0      # sustained confusion this long (s) -> a hint
easier_frustrated_s = 15.0  # sustained frustration this long (s) -> a lower difficulty
call_confused_s = 25.0      # confusion persisting this long (s, > hint_confused_s) -> call the teacher
release_s = 4.0             # hysteresis: an episode ends once its state has been absent this long (s)
min_interval_s = 15.0       # at least this long (s) between two automatic actions
call_on_request = true      # the student's own request (the lab server, the student's page) calls
server = "lab_server.jsonl" # the lab server (absent: none): a JSON-lines file (relative to the
                            # lab file), "udp://HOST:PORT" or "tcp://HOST:PORT" (one JSON object a line)
```

"Sustained" is measured over the episode: from the first tick the state is decided to the newest,
bridging gaps (no decision, another state) shorter than ``release_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from labdrone.config_reader import TableReader

__all__ = ["InterventionsConfig", "LabServerTarget", "parse_interventions", "parse_server"]


@dataclass(frozen=True)
class LabServerTarget:
    """Where intervention and call events go as JSON lines: a file, or a UDP/TCP socket.

    Attributes
    ----------
    kind : str
        ``"file"``, ``"udp"`` or ``"tcp"``.
    path : Path or None
        The JSON-lines file (``kind == "file"``; created or appended to).
    host : str
        Socket host (``udp``/``tcp``).
    port : int
        Socket port (``udp``/``tcp``).
    """

    kind: str
    path: Path | None = None
    host: str = ""
    port: int = 0

    def describe(self) -> str:
        return str(self.path) if self.kind == "file" else f"{self.kind}://{self.host}:{self.port}"


@dataclass(frozen=True)
class InterventionsConfig:
    """The thresholds of the intervention policy (``[interventions]``; times in s).

    Attributes
    ----------
    enabled : bool
        Automatic interventions on; off, only the student's request calls the teacher.
    hint_confused_s : float
        Sustained confusion that earns a hint.
    easier_frustrated_s : float
        Sustained frustration that lowers the difficulty.
    call_confused_s : float
        Confusion persisting past this longer limit calls the teacher (> ``hint_confused_s``).
    release_s : float
        An episode of a state ends once that state has not been decided for this long.
    min_interval_s : float
        Shortest time between two automatic actions (a due action waits for it).
    call_on_request : bool
        The student's own request calls the teacher (not subject to ``min_interval_s``).
    server : LabServerTarget or None
        The lab server (None: actions stay on board: blackboard, ground station, flight record).
    """

    enabled: bool = True
    hint_confused_s: float = 10.0
    easier_frustrated_s: float = 15.0
    call_confused_s: float = 25.0
    release_s: float = 4.0
    min_interval_s: float = 15.0
    call_on_request: bool = True
    server: LabServerTarget | None = None

    def __post_init__(self) -> None:
        for key in ("hint_confused_s", "easier_frustrated_s", "call_confused_s", "release_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"InterventionsConfig.{key}: expected a positive number of seconds; got {v!r}")
        if not (math.isfinite(self.min_interval_s) and self.min_interval_s >= 0.0):
            raise ValueError(f"InterventionsConfig.min_interval_s: expected >= 0 s; got {self.min_interval_s!r}")
        if not self.call_confused_s > self.hint_confused_s:
            raise ValueError("InterventionsConfig.call_confused_s: expected a longer limit than hint_confused_s "
                             f"({self.hint_confused_s} s); got {self.call_confused_s!r}")


def parse_server(r: TableReader, key: str = "server") -> LabServerTarget | None:
    """``udp://HOST:PORT``, ``tcp://HOST:PORT`` or a file path relative to the lab file; None when
    the key is absent."""
    if not r.has(key):
        return None
    text = r.str(key)
    for scheme in ("udp", "tcp"):
        prefix = f"{scheme}://"
        if text.startswith(prefix):
            host, sep, port = text[len(prefix):].rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise r.error(key, f"{prefix}HOST:PORT with a port in 1..65535", text)
            return LabServerTarget(scheme, host=host, port=int(port))
    if "://" in text:
        raise r.error(key, "a JSON-lines file path, udp://HOST:PORT or tcp://HOST:PORT", text)
    path = (r.file.parent / text).resolve()
    if path.is_dir():
        raise r.error(key, "a file path (a directory was named)", text)
    return LabServerTarget("file", path=path)


def parse_interventions(r: TableReader) -> InterventionsConfig:
    """The ``[interventions]`` table (empty: the defaults); errors name the file, key, expected, got."""
    d = InterventionsConfig()
    seconds = dict(lo=0.0, hi=3600.0, lo_open=True)
    hint = r.float("hint_confused_s", d.hint_confused_s, **seconds)
    call = r.float("call_confused_s", d.call_confused_s, **seconds)
    if not call > hint:
        raise r.error("call_confused_s", f"a longer limit than hint_confused_s ({hint} s)", call)
    cfg = InterventionsConfig(
        enabled=r.bool("enabled", d.enabled),
        hint_confused_s=hint,
        easier_frustrated_s=r.float("easier_frustrated_s", d.easier_frustrated_s, **seconds),
        call_confused_s=call,
        release_s=r.float("release_s", d.release_s, lo=0.0, hi=600.0, lo_open=True),
        min_interval_s=r.float("min_interval_s", d.min_interval_s, lo=0.0, hi=3600.0),
        call_on_request=r.bool("call_on_request", d.call_on_request),
        server=parse_server(r),
    )
    r.finish()
    return cfg
