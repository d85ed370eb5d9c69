"""``labdrone report RECORD --web [HOST:]PORT``: the page replaying a finished flight record.

`RecordReplay.load` reads what ``labdrone run --record DIR`` wrote: the per-tick rows
(``mission.npz``: stage, tracking, battery, source, height), ``mission.json`` (stage log,
instrument, events: the inspection's end and time held centred, the student's decisions and
masses), the tree's status changes (``flight_record.jsonl``) drawn on the tree of the run
(``web/tree.svg`` and ``web/tree.json``, written when the run had ``--web``; without them no
tree view), and the video:

- a recording in the record directory (``camera.mp4``/``.mkv``/``.ts``, e.g. from ``labdrone run
  --video DIR/camera.mp4``), decoded on demand; its frames carry the outline and caption the
  recording drew. Its first frame is placed at the first tick's time (the recording's time stamps
  start at 0 there, `labdrone.telemetry.video`), so it may be off by up to a frame period;
- else the ``snapshots/*.png`` (one every few seconds of tracking, outline drawn), each shown from
  its time on.

`ReplayPlayer` is the replay's clock on the server loop (play, pause, seek, speed), feeding the
hub's boxes as the live taps do; the page is the same, its controls replaced by the replay bar.
"""

from __future__ import annotations

import asyncio
import bisect
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .handover import Mailbox
from .server import PageInfo, WebHub, WebServer
from .state import FrameItem, MissionView
from .tree_view import status_char

__all__ = ["RecordError", "RecordReplay", "ReplayPlayer", "serve_record", "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".mp4", ".mkv", ".ts")


class RecordError(ValueError):
    """A directory that cannot be replayed; the message says what is missing."""


@dataclass
class _Video:
    """On-demand decoding of a recorded video: the newest frame at or before a time."""

    path: Path
    t0: float
    _container: Any = None
    _frames: Any = None
    _current: tuple[float, np.ndarray, int] | None = None
    _next: tuple[float, np.ndarray, int] | None = None
    _first_time: float | None = None
    _seq: int = 0

    def _open(self) -> None:
        import av

        if self._container is not None:
            self._container.close()
        self._container = av.open(str(self.path))
        self._frames = self._container.decode(video=0)
        self._current = self._next = None
        self._seq = 0

    def _read(self) -> tuple[float, np.ndarray, int] | None:
        try:
            frame = next(self._frames)
        except (StopIteration, Exception):  # noqa: BLE001 - a truncated recording ends the video
            return None
        t = float(frame.time or 0.0)
        if self._first_time is None:
            self._first_time = t
        self._seq += 1
        return self.t0 + (t - self._first_time), frame.to_ndarray(format="bgr24"), self._seq

    def at(self, t: float) -> tuple[float, np.ndarray, int] | None:
        if self._container is None or (self._current is not None and t < self._current[0]):
            self._open()
            self._next = self._read()
        while self._next is not None and self._next[0] <= t:
            self._current = self._next
            self._next = self._read()
        return self._current

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = None


@dataclass
class RecordReplay:
    """A flight record as a timeline (see the module docstring)."""

    record: Path
    rows: dict[str, np.ndarray]
    meta: dict[str, Any]
    node_count: int
    svg: str | None
    changes: list[tuple[float, int, str]]  # (t, node index, status char), in time order
    snapshots: list[tuple[float, Path]] = field(default_factory=list)
    video: _Video | None = None

    @property
    def t_start(self) -> float:
        return float(self.rows["t"][0])

    @property
    def t_end(self) -> float:
        return float(self.rows["t"][-1])

    @classmethod
    def load(cls, record: str | Path) -> "RecordReplay":
        """Read a record directory; `RecordError` naming what is missing or unreadable."""
        d = Path(record)
        if not (d / "mission.npz").is_file() or not (d / "mission.json").is_file():
            raise RecordError(f"{d} is not a mission flight record (no mission.npz / mission.json; write one with "
                              "labdrone run TREE --record DIR)")
        try:
            with np.load(d / "mission.npz") as npz:
                rows = {k: npz[k] for k in ("t", "stage", "track", "track_method", "track_score", "battery",
                                            "source", "switch", "z")}
            meta = json.loads((d / "mission.json").read_text(encoding="utf-8"))
        except (OSError, KeyError, ValueError) as exc:
            raise RecordError(f"{d}: cannot read the mission record: {exc}") from None
        if len(rows["t"]) == 0:
            raise RecordError(f"{d}: the mission record has no ticks")
        svg, paths = None, []
        tree_json = d / "web" / "tree.json"
        if tree_json.is_file():
            try:
                paths = json.loads(tree_json.read_text(encoding="utf-8"))["paths"]
                svg_path = d / "web" / "tree.svg"
                svg = svg_path.read_text(encoding="utf-8") if svg_path.is_file() else None
            except (OSError, KeyError, ValueError) as exc:
                raise RecordError(f"{tree_json}: cannot read the tree of the run: {exc}") from None
        changes = _status_changes(d / "flight_record.jsonl", {p: i for i, p in enumerate(paths)})
        snapshots = []
        for png in sorted((d / "snapshots").glob("*.png")) if (d / "snapshots").is_dir() else []:
            try:
                snapshots.append((float(png.stem.split("_", 1)[0]), png))
            except ValueError:
                continue
        videos = sorted(p for p in d.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file())
        video = _Video(videos[0], float(rows["t"][0])) if videos else None
        return cls(d, rows, meta, len(paths), svg, changes, snapshots, video)

    def view_at(self, t: float, statuses: str) -> MissionView:
        """The mission snapshot of the tick at or before ``t``."""
        r = self.rows
        i = max(0, bisect.bisect_right(r["t"], t) - 1)
        log = tuple((float(a), str(b)) for a, b in self.meta.get("stage_log", []) if a <= t)
        events = self.meta.get("events", [])
        centred = math.nan
        decision, masses = None, None
        for e in events:
            if e.get("t", math.inf) > t:
                continue
            if e.get("event") == "inspect_end":
                centred = float(e.get("centred_s", math.nan))
            elif e.get("event") == "student_state":
                decision, masses = e.get("state"), e.get("masses")
        return MissionView(
            t=float(r["t"][i]), stage=str(r["stage"][i]), stage_log=log, instrument=str(self.meta.get("instrument", "")),
            inspect_s=math.nan, centred_s=centred, centred_goal_s=math.nan, tracking=str(r["track"][i]),
            track_target="", track_method=str(r["track_method"][i]), track_score=float(r["track_score"][i]),
            battery=float(r["battery"][i]), control_state="", source=str(r["source"][i]),
            source_mode=str(r["switch"][i]), failsafe=str(self.meta.get("summary", {}).get("failsafe", "")),
            z=float(r["z"][i]), student_state=decision, student_masses=masses, statuses=statuses)

    def frame_at(self, t: float) -> FrameItem | None:
        """The video frame (or snapshot) shown at ``t``, or None before the first."""
        stage = str(self.rows["stage"][max(0, bisect.bisect_right(self.rows["t"], t) - 1)])
        if self.video is not None:
            got = self.video.at(t)
            if got is None:
                return None
            ft, image, seq = got
            return FrameItem(ft, seq, "recorded", image, None, stage, "", 0.0)
        times = [s for s, _ in self.snapshots]
        k = bisect.bisect_right(times, t) - 1
        if k < 0:
            return None
        image = cv2.imread(str(self.snapshots[k][1]), cv2.IMREAD_COLOR)
        if image is None:
            return None
        return FrameItem(times[k], k + 1, "snapshot", image, None, stage, "", 0.0)

    def close(self) -> None:
        if self.video is not None:
            self.video.close()


def _status_changes(path: Path, index: dict[str, int]) -> list[tuple[float, int, str]]:
    if not path.is_file() or not index:
        return []
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except ValueError:
                continue
            k = index.get(row.get("path", ""))
            if k is not None and "new" in row:
                out.append((float(row["t"]), k, status_char(str(row["new"]))))
    return out


class ReplayPlayer:
    """The replay's clock on the server loop (see the module docstring).

    Parameters
    ----------
    replay : RecordReplay
    frames, states : Mailbox
        The hub's boxes.
    rate_hz : float
        Replay steps per (wall) second.
    """

    def __init__(self, replay: RecordReplay, frames: Mailbox, states: Mailbox, *, rate_hz: float = 30.0) -> None:
        self.replay = replay
        self.frames = frames
        self.states = states
        self.period_s = 1.0 / rate_hz
        self.t = replay.t_start
        self.speed = 1.0
        self.playing = True
        self._applied = 0
        self._statuses = ["I"] * replay.node_count
        self._frame_key: tuple[float, int] | None = None
        self._moved = True

    def control(self, body: dict[str, Any]) -> None:
        """A page's ``{"op": "replay", "action": ...}``; ValueError for a bad one."""
        action = body.get("action")
        if action == "play":
            if self.t >= self.replay.t_end:
                self.seek(self.replay.t_start)
            self.playing = True
        elif action == "pause":
            self.playing = False
        elif action == "seek":
            t = body.get("t")
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
                raise ValueError(f"replay seek: t must be a number of seconds; got {t!r}")
            self.seek(float(t))
        elif action == "speed":
            s = body.get("speed")
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0.1 <= s <= 16:
                raise ValueError(f"replay speed: expected a number in [0.1, 16]; got {s!r}")
            self.speed = float(s)
        else:
            raise ValueError(f"replay: action must be play, pause, seek or speed; got {action!r}")
        self._moved = True

    def seek(self, t: float) -> None:
        t = min(max(t, self.replay.t_start), self.replay.t_end)
        if t < self.t:
            self._applied = 0
            self._statuses = ["I"] * self.replay.node_count
        self.t = t
        self._moved = True

    def _apply(self) -> str:
        changes = self.replay.changes
        while self._applied < len(changes) and changes[self._applied][0] <= self.t:
            _, k, c = changes[self._applied]
            self._statuses[k] = c
            self._applied += 1
        return "".join(self._statuses)

    def step(self, dt: float) -> bool:
        """Advance by ``dt`` wall seconds (times the speed) when playing; True when the view moved."""
        moved = self._moved
        if self.playing:
            self.t = min(self.replay.t_end, self.t + dt * self.speed)
            if self.t >= self.replay.t_end:
                self.playing = False
            moved = True
        self._moved = False
        if moved:
            statuses = self._apply()
            self.states.put(self.replay.view_at(self.t, statuses))
            frame = self.replay.frame_at(self.t)
            if frame is not None and (frame.t, frame.seq) != self._frame_key:
                self._frame_key = (frame.t, frame.seq)
                self.frames.put(frame)
        return moved

    def position(self) -> dict[str, Any]:
        return {"type": "replay", "t": round(self.t, 3), "t_start": self.replay.t_start, "t_end": self.replay.t_end,
                "playing": self.playing, "speed": self.speed}

    async def run(self, hub: WebHub) -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        last_position = -math.inf
        while True:
            await asyncio.sleep(self.period_s)
            now = loop.time()
            moved = self.step(now - last)
            last = now
            if moved and now - last_position >= 0.25:
                last_position = now
                hub.broadcast(self.position())


def serve_record(record: str | Path, address: str, *, out: Any = sys.stdout, block: bool = True) -> WebServer:
    """Serve the replay page of ``record`` at ``[HOST:]PORT`` (loopback only); with ``block``,
    until Ctrl-C. Raises `RecordError`, ValueError (address) or OSError (cannot listen)."""
    from labdrone.lab.web import is_loopback

    from .live import parse_web_address

    host, port = parse_web_address(address)
    host = host or "127.0.0.1"
    if not is_loopback(host):
        raise ValueError(f"--web {address!r}: the record viewer listens on loopback only; got {host}")
    replay = RecordReplay.load(record)
    frames: Mailbox = Mailbox(size=1)
    states: Mailbox = Mailbox(size=1)
    player = ReplayPlayer(replay, frames, states)
    info = PageInfo(mode="replay", lab=str(replay.meta.get("lab", "")) or Path(record).name,
                    instruments=(str(replay.meta.get("instrument", "")),), inspect_s=math.nan,
                    node_count=replay.node_count, record=str(record))
    hub = WebHub(info=info, svg=replay.svg, frames=frames, states=states, access=None, channel=None, secret=None,
                 replay=player)
    server = WebServer(hub, host=host, port=port).start()
    print(f"web: replaying {record} at {server.url} (Ctrl-C to stop)", file=out, flush=True)
    if not block:
        return server
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        replay.close()
    return server
