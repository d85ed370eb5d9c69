"""The tick-thread taps: what the page is handed about each frame and each tick."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from py_trees.common import Status

from labdrone.bt.blackboard import Blackboard
from labdrone.executive.web.handover import Mailbox
from labdrone.executive.web.state import FrameTap, StateTap


def view(found: bool):
    corners = np.array([[1.0, 2], [3, 2], [3, 4], [1, 4]])
    return SimpleNamespace(target="oscilloscope", result=SimpleNamespace(
        found=found, corners_px=corners if found else None, status=SimpleNamespace(value="tracked" if found else "lost"),
        method=SimpleNamespace(value="ecc"), score=0.97))


def test_frame_tap_copies_each_new_frame_once_with_the_outline_only_when_found():
    """Each (camera, seq) once; the image is a copy; corners only when the tracker found the target."""
    mission = SimpleNamespace(stage="INSPECT")
    box = Mailbox(size=8)
    tap = FrameTap(mission, box, monotonic=lambda: 12.5)
    image = np.zeros((4, 6), np.uint8)
    frame = SimpleNamespace(t_capture=3.0, seq=7, camera=SimpleNamespace(value="front"), image=image)
    tap(frame, view(True))
    tap(frame, view(True))  # the same frame again (no new one this tick)
    tap(SimpleNamespace(t_capture=3.1, seq=8, camera=frame.camera, image=image), view(False))
    items = box.take()
    assert [i.seq for i in items] == [7, 8]
    assert items[0].corners.tolist() == [[1, 2], [3, 2], [3, 4], [1, 4]] and items[1].corners is None
    image[0, 0] = 255
    assert items[0].image[0, 0] == 0 and items[0].image is not image
    assert (items[0].stage, items[0].target, items[0].camera, items[0].handed_s) == ("INSPECT", "oscilloscope",
                                                                                    "front", 12.5)


def test_state_tap_reports_stage_centring_tracking_battery_source_student_and_statuses():
    """The snapshot carries the mission's figures of the tick, the running inspection leaf's own
    count, the asked inspection time, the student's decision and masses, one status per node."""
    class Leaf:
        NODE_ID = "InspectInstrument"
        status = Status.RUNNING
        centred_s = 2.5
        duration = 5.0

    other = SimpleNamespace(status=Status.SUCCESS)
    board = Blackboard()
    board.set("inspect_s", 5.0)
    step = SimpleNamespace(masses=lambda: {"flow": 0.6, "Ω": 0.4})
    mission = SimpleNamespace(
        stage="INSPECT", stage_log=[(0.0, "IDLE"), (3.0, "INITIALISE"), (20.0, "INSPECT")], instrument="oscilloscope",
        estimator=SimpleNamespace(state=lambda: SimpleNamespace(source="object", x=np.array([0, 0, 1.05]))),
        navdata=SimpleNamespace(latest=SimpleNamespace(battery=0.93, control_state=SimpleNamespace(name="FLYING"))),
        track=view(True), request=SimpleNamespace(target="oscilloscope"), blackboard=board,
        options=SimpleNamespace(inspect_s=20.0), switch=SimpleNamespace(mode="object"), failsafe="",
        student=SimpleNamespace(decision="flow", service=SimpleNamespace(latest=lambda: step)))
    box = Mailbox()
    StateTap(mission, [other, Leaf()], box)(21.0)
    v = box.take()[0]
    assert (v.stage, [s for _, s in v.stage_log], v.inspect_s, v.centred_s, v.centred_goal_s) == (
        "INSPECT", ["IDLE", "INITIALISE", "INSPECT"], 5.0, 2.5, 5.0)
    assert (v.tracking, v.track_method, v.battery, v.control_state, v.source, v.source_mode, v.z) == (
        "tracked", "ecc", 0.93, "FLYING", "object", "object", 1.05)
    assert (v.student_state, v.student_masses, v.statuses) == ("flow", {"flow": 0.6, "Ω": 0.4}, "SR")
    d = v.as_dict()
    mission.student, mission.request, mission.navdata.latest = None, None, None
    StateTap(mission, [other], box)(22.0)
    w = box.take()[0]
    assert w.tracking == "off" and w.student_state is None and math.isnan(w.battery) and math.isnan(w.centred_s)
    assert d["battery"] == 0.93 and w.as_dict()["battery"] is None  # NaN is not JSON
