"""What the page shows, taken on the tick thread: the mission snapshot and the camera frames.

Two taps run on the tick thread and only look (they never write to the mission, the tree or
the drone), then hand their result to the server through a `Mailbox` (drops, never waits):

- `FrameTap`, a `MissionContext` frame listener: each new camera frame (a copy of the image),
  with the tracked outline when the tracker found its target in that very frame, the stage and
  the target, stamped with the hand-over time for the latency figure;
- `StateTap`, a runner after-tick hook: a `MissionView` of the tick -- stage and stage log,
  instrument, the inspection's time held centred (the running ``InspectInstrument`` leaf's own
  count, what decides the stage), tracking, battery, localisation source, failsafe, the
  student's decision and masses when the affect estimator runs, and every node's status.

The six stages (thesis §3.8.2) are `SIX_STAGES`; the mission may also be IDLE, TEACHER_CALL,
FAILSAFE or EMERGENCY (`labdrone.executive.mission.STAGES`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from py_trees.common import Status

from .handover import Mailbox
from .tree_view import status_string

__all__ = ["SIX_STAGES", "FrameItem", "MissionView", "FrameTap", "StateTap"]

SIX_STAGES = ("INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND")


@dataclass(frozen=True, eq=False)
class FrameItem:
    """One camera frame for the page.

    Attributes
    ----------
    t : float
        Capture time on the executive clock (s).
    seq : int
        The drone's frame number.
    camera : str
        ``"front"`` or ``"bottom"``.
    image : ndarray
        uint8 (H, W) grey or (H, W, 3) BGR, the page's own copy.
    corners : ndarray (4, 2) or None
        The tracked outline in this frame (px, image frame; pixel centres at integers).
    stage, target : str
        The stage when it was handed over, the tracked target ("" when none).
    handed_s : float
        Monotonic time (s) of the hand-over: the start of the web path's latency.
    """

    t: float
    seq: int
    camera: str
    image: NDArray[np.uint8] = field(repr=False)
    corners: NDArray[np.float64] | None
    stage: str
    target: str
    handed_s: float


@dataclass(frozen=True)
class MissionView:
    """One tick's mission snapshot (times in s on the executive clock, battery as a fraction).

    ``centred_s``/``centred_goal_s``: the inspection leaf's time seen centred and its goal
    (NaN before the inspection). ``statuses``: one character per tree node (`tree_view`).
    ``student_masses``: fused mass by focal set, None unless the student is watched.
    """

    t: float
    stage: str
    stage_log: tuple[tuple[float, str], ...]
    instrument: str
    inspect_s: float
    centred_s: float
    centred_goal_s: float
    tracking: str
    track_target: str
    track_method: str
    track_score: float
    battery: float
    control_state: str
    source: str
    source_mode: str
    failsafe: str
    z: float
    student_state: str | None
    student_masses: dict[str, float] | None
    statuses: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN as None, numbers rounded for the page)."""
        def num(v: float, nd: int = 3) -> float | None:
            return None if not math.isfinite(v) else round(float(v), nd)

        return {
            "t": num(self.t), "stage": self.stage, "stage_log": [[num(t, 2), s] for t, s in self.stage_log],
            "instrument": self.instrument, "inspect_s": num(self.inspect_s, 2),
            "centred_s": num(self.centred_s, 2), "centred_goal_s": num(self.centred_goal_s, 2),
            "tracking": self.tracking, "track_target": self.track_target, "track_method": self.track_method,
            "track_score": num(self.track_score), "battery": num(self.battery), "control_state": self.control_state,
            "source": self.source, "source_mode": self.source_mode, "failsafe": self.failsafe, "z": num(self.z),
            "student_state": self.student_state,
            "student_masses": None if self.student_masses is None else
            {k: round(float(v), 4) for k, v in self.student_masses.items()},
            "statuses": self.statuses,
        }


class FrameTap:
    """`MissionContext` frame listener handing each new frame to ``box`` (see the module docstring).

    Parameters
    ----------
    mission : MissionContext
        Read for the stage.
    box : Mailbox of FrameItem
    monotonic : callable () -> float
        Stamps the hand-over (latency measurement only).
    """

    def __init__(self, mission: Any, box: Mailbox, *, monotonic: Callable[[], float] = time.perf_counter) -> None:
        self.mission = mission
        self.box = box
        self._monotonic = monotonic
        self._last: tuple[Any, int] | None = None

    def __call__(self, frame: Any, view: Any) -> None:
        key = (frame.camera, frame.seq)
        if key == self._last:
            return
        self._last = key
        found = view is not None and view.result.found
        corners = view.result.corners_px if found else None
        self.box.put(FrameItem(
            t=float(frame.t_capture), seq=int(frame.seq), camera=getattr(frame.camera, "value", str(frame.camera)),
            image=frame.image.copy(), corners=None if corners is None else np.array(corners, dtype=np.float64),
            stage=self.mission.stage, target=view.target if view is not None else "",
            handed_s=self._monotonic()))


class StateTap:
    """Runner after-tick hook handing a `MissionView` of each tick to ``box``.

    Parameters
    ----------
    mission : MissionContext
    nodes : sequence of Behaviour
        The tree's nodes in pre-order (`tree_view.TreeIndex.nodes`).
    box : Mailbox of MissionView
    """

    def __init__(self, mission: Any, nodes: Any, box: Mailbox) -> None:
        self.mission = mission
        self.nodes = tuple(nodes)
        self.box = box
        self._inspect = tuple(n for n in self.nodes if getattr(n, "NODE_ID", "") == "InspectInstrument")
        self._centred = (math.nan, math.nan)
        self._stage_log: tuple[tuple[float, str], ...] = ()
        self._student_step: Any = None
        self._masses: dict[str, float] | None = None

    def _centring(self) -> tuple[float, float]:
        for leaf in self._inspect:
            if leaf.status == Status.RUNNING and hasattr(leaf, "centred_s"):
                self._centred = (float(leaf.centred_s), float(leaf.duration))
        return self._centred

    def _student(self) -> tuple[str | None, dict[str, float] | None]:
        feed = self.mission.student
        if feed is None:
            return None, None
        step = feed.service.latest()
        if step is not self._student_step:
            self._student_step = step
            self._masses = None if step is None else step.masses()
        return (feed.decision or "none") if step is not None else None, self._masses

    def __call__(self, t: float) -> None:
        m = self.mission
        if len(m.stage_log) != len(self._stage_log):
            self._stage_log = tuple((float(a), str(b)) for a, b in m.stage_log)
        est = m.estimator.state()
        latest = m.navdata.latest
        view = m.track
        tracking = "off" if m.request is None else ("-" if view is None else view.result.status.value)
        bb = m.blackboard
        inspect_s = bb.get("inspect_s") if bb is not None and bb.contains("inspect_s") else m.options.inspect_s
        centred, goal = self._centring()
        decision, masses = self._student()
        self.box.put(MissionView(
            t=float(t), stage=m.stage, stage_log=self._stage_log, instrument=m.instrument,
            inspect_s=float(inspect_s), centred_s=centred, centred_goal_s=goal, tracking=tracking,
            track_target="" if m.request is None else m.request.target,
            track_method="" if view is None else view.result.method.value,
            track_score=math.nan if view is None else float(view.result.score),
            battery=math.nan if latest is None else float(latest.battery),
            control_state="" if latest is None else latest.control_state.name,
            source=est.source, source_mode=str(m.switch.mode), failsafe=m.failsafe, z=float(est.x[2]),
            student_state=decision, student_masses=masses, statuses=status_string(self.nodes)))
