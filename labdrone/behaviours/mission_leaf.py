"""The base of the mission leaves: the ``mission`` service and a controlled end of flight control.

Mission leaves act through `labdrone.executive.mission.MissionContext` (estimator, autopilot,
trackers, landmarks, stage); they never see the drone's ground truth. A leaf that gives the
autopilot a target (`FlightLeaf`) releases it whenever it ends — success, failure or halted by
a failsafe — so the drone hovers instead of flying on towards a target nobody watches.
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from labdrone.bt.base import Leaf
from labdrone.bt.ports import PortValues

__all__ = ["MissionLeaf", "FlightLeaf", "new_results"]


class MissionLeaf(Leaf):
    """A leaf with the ``mission`` service."""

    SERVICES = ("mission",)

    def __init__(self, name: str, *, ports: PortValues, mission: Any):
        super().__init__(name, ports=ports)
        self.mission = mission


class FlightLeaf(MissionLeaf):
    """A mission leaf that flies the autopilot; the target is released when it ends."""

    def terminate(self, new_status: Status) -> None:
        self.mission.release_control()
        if new_status == Status.FAILURE:
            self.mission.failed(self.name, self.feedback_message)


def new_results(leaf: Any, target: str) -> Any:
    """The newest track view of ``target`` if it is newer than the last one ``leaf`` saw, else None
    (a leaf counts each camera frame once, though it ticks at 30 Hz and frames arrive unevenly)."""
    view = leaf.mission.track
    if view is None or view.target != target or view.t_capture <= getattr(leaf, "_seen_t", -1e18):
        return None
    leaf._seen_t = view.t_capture
    return view
