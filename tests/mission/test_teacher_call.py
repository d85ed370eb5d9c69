"""The teacher call (thesis §4.7, issue 13) in the simulator, judged from ground truth.

- A call asked during the inspection pre-empts it (stage 7 TEACHER_CALL): the drone flies to the
  teacher, finds the face and holds the front camera within 10 cm of ``teacher_standoff_m`` from
  it, the face within 5 cm of the optical axis, square within 10 deg, for at least 90 % of the
  held time; then the inspection resumes with the centred time it had and the mission lands on
  the pad (within 10 cm).
- Fig. 4.21: the teacher walks 1 m sideways while turning the head 30 deg; the drone follows and
  has the centred view back within 5 s.
- The face lost (the teacher turns away): the drone holds where it was, searches by turning, ends
  the call after the hold's timeout, never coming nearer the teacher, and goes home.
- MAV_CMD_USER_2 from a pymavlink ground station on loopback: call and release acknowledged and
  acted on; refused with a reason without a teacher in the lab and during a failsafe.
- The policy end to end: a synthetic student confused for 45 s beside the mission calls the
  teacher by itself; one confused for 8 s does not.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from labdrone.drone.types import CameraId
from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup
from labdrone.executive.report_command import make_report
from labdrone.executive.teacher_record import call_figures, truth_view, view_ok

from .conftest import MAIN_TREE, TREES, lab_variant

pytestmark = [pytest.mark.slow]

CALL_ONLY = str(Path(__file__).with_name("data") / "teacher_call_only.xml")
STUDENTS = TREES / "students"


def _ask_at(t_ask: float, key: str = "intervention_call_teacher"):
    """A before-tick hook factory writing the policy's call request at ``t_ask`` (as the policy does)."""
    def factory(session):
        mission = session.services.mission
        done = []

        def hook(t: float) -> None:
            if t >= t_ask and not done:
                mission.blackboard.set(key, t)
                done.append(t)
        return hook
    return factory


def _events(run, kind):
    return [(t, d) for t, k, d in run.mission.log.events if k == kind]


# One seed here; benchmarks/campaign.py --mode teacher-call flies the call over many.
@pytest.fixture(scope="module", params=[0], ids=["seed0"])
def call_flight(request, tmp_path_factory):
    record = tmp_path_factory.mktemp(f"teacher_call_{request.param}")
    run = fly_mission(MAIN_TREE, seed=request.param, record=str(record), before_tick=_ask_at(28.0), max_time=300)
    return run, record


def test_the_call_pre_empts_the_inspection_as_stage_7(call_flight):
    """INSPECT -> TEACHER_CALL -> DETECT -> INSPECT -> home; stage 7 in the telemetry's
    HEARTBEAT custom_mode while the call runs."""
    run, record = call_flight
    names = [n for _, n in run.mission.stage_log if n != "IDLE"]
    i = names.index("TEACHER_CALL")
    assert names[i - 1] == "INSPECT" and names[i + 1:i + 3] == ["DETECT", "INSPECT"]
    assert names[-3:] == ["GO_HOME", "FIND_PAD", "LAND"] and "FAILSAFE" not in names
    log = mavutil.mavlink_connection(str(record / "telemetry.tlog"), dialect="development")
    modes = set()
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        if msg.get_srcSystem() == 1:
            modes.add(msg.custom_mode)
    assert 7 in modes and 3 in modes


def test_the_hold_keeps_the_face_centred_at_the_standoff(call_flight):
    """Truth: >= 90 % of the held time within 10 cm of the stand-off, face within 5 cm of the
    optical axis, square within 10 deg; the full teacher_call_s held; never nearer than 1 m."""
    run, _ = call_flight
    [fig] = call_figures(run.mission, run.drone.truth)
    assert fig["held"] and fig["hold_s"] >= run.mission.lab.mission.teacher_call_s - 0.05
    assert fig["ok_fraction"] >= 0.90, fig
    assert fig["min_distance_m"] >= 1.0


def test_the_run_summary_prints_a_line_per_call_with_its_figures(call_flight):
    """`labdrone run`'s summary line for the call: its source, the stage it pre-empted, the time
    held and the truth's in-view share, each the figure `call_figures` computed (to the digits
    printed)."""
    from labdrone.executive.run_command import _teacher_calls

    run, _ = call_flight
    [fig] = call_figures(run.mission, run.drone.truth)
    [line] = _teacher_calls(run.mission, run.drone.truth).splitlines()
    assert line.startswith(f"  teacher call ({fig['source']}, {fig['pre_empted']} pre-empted): "), line
    assert f"held {fig['hold_s']:.1f} s at {fig['standoff_m']:.2f} m" in line, line
    assert f"in view {100 * fig['ok_fraction']:.0f} %" in line and f"closest {fig['min_distance_m']:.2f} m" in line
    assert _teacher_calls(run.mission, None).count("in view") == 0  # no truth: no truth figures


def test_the_inspection_resumes_with_its_centred_time_and_the_mission_completes(call_flight):
    """The pre-empted inspection keeps its centred seconds; the resumed one adds the rest (20 s
    in all); the drone lands within 10 cm of the pad centre."""
    run, _ = call_flight
    ends = _events(run, "inspect_end")
    assert [d["status"] for _, d in ends] == ["INVALID", "SUCCESS"]
    kept = ends[0][1]["centred_s"]
    assert kept > 1.0
    [(_, resume)] = _events(run, "inspect_resume")
    assert resume["centred_s"] == pytest.approx(kept)
    assert ends[1][1]["centred_s"] >= run.mission.options.inspect_s
    assert ends[1][0] - _events(run, "inspect_start")[1][0] < run.mission.options.inspect_s - kept + 10.0
    segments = sum(e[0] - s[0] for (s, e) in zip(_events(run, "inspect_start"), ends))
    assert run.summary.inspection_s == pytest.approx(segments)  # both parts of the inspection
    assert run.summary.centred_fraction >= 0.90
    assert run.result.ok and run.summary.landed and run.summary.landing_error_m <= 0.10


def test_the_record_and_the_report_show_the_call(call_flight, tmp_path):
    """teacher.npz rows cover the call with truth columns; labdrone report draws teacher.png and
    lists the call in the summary."""
    run, record = call_flight
    d = np.load(record / "teacher.npz")
    assert {"est_distance", "true_distance", "true_offset", "true_face_yaw_deg", "phase"} <= set(d.files)
    assert (d["phase"] == "hold").sum() > 25 * 30 * 0.8
    written = make_report(record, tmp_path)
    assert tmp_path / "teacher.png" in written
    summary = (tmp_path / "summary.md").read_text()
    assert "teacher call 1" in summary and "in view" in summary


def _teacher_path_lab(directory: Path, path_toml: str) -> str:
    return lab_variant(directory, replace={r"^present = true$": "present = true\n" + path_toml})


def test_fig_4_21_the_drone_follows_the_teacher(lab_dir):
    """The teacher walks 1 m sideways in 2 s while turning the head 30 deg (28-30 s, during the
    hold): the view is lost while they move and is centred again (criterion held for 1 s) within
    5 s after they stop."""
    (lab_dir / "follow").mkdir()
    lab = _teacher_path_lab(lab_dir / "follow", """
[[teacher.path]]
t_s = 28.0
center_m = [2.5, -2.75, 1.2]
facing_deg = 90.0
[[teacher.path]]
t_s = 30.0
center_m = [3.5, -2.75, 1.2]
facing_deg = 120.0
""")
    run = fly_mission(CALL_ONLY, seed=0, lab_path=lab, entries={"intervention_call_teacher": 0.0}, max_time=200)
    [fig] = call_figures(run.mission, run.drone.truth)
    assert fig["held"] and fig["t_hold"] < 27.0
    ts = np.arange(28.0, 40.0, 0.05)
    view = truth_view(run.mission.lab, run.mission.camera_to_body[CameraId.FRONT], run.drone.truth, ts)
    ok = view_ok(view, run.mission.lab.mission.teacher_standoff_m)
    assert not ok[(ts > 28.5) & (ts < 30.0)].all(), "the walk should move the face off the view"
    run_1s = int(round(1.0 / 0.05))
    back = next(ts[i] for i in range(len(ts) - run_1s) if ts[i] >= 30.0 and ok[i:i + run_1s].all())
    assert back - 30.0 <= 5.0
    assert abs(view["face_yaw_deg"][ts >= back + 1.0]).max() < 10.0
    assert run.result.ok and run.summary.landed


def test_the_face_lost_holds_searches_and_resumes_without_drifting_into_the_teacher(lab_dir):
    """The teacher turns away (28-29.5 s): the face is lost; the drone stays within 20 cm of
    where it held, turns to search, ends the call after lost_timeout (10 s) and flies home; the
    camera is never nearer the face than 1 m."""
    (lab_dir / "away").mkdir()
    lab = _teacher_path_lab(lab_dir / "away", """
[[teacher.path]]
t_s = 28.0
center_m = [2.5, -2.75, 1.2]
facing_deg = 90.0
[[teacher.path]]
t_s = 29.5
center_m = [2.5, -2.75, 1.2]
facing_deg = -90.0
""")
    run = fly_mission(CALL_ONLY, seed=0, lab_path=lab, entries={"intervention_call_teacher": 0.0}, max_time=200)
    [(t_end, end)] = _events(run, "teacher_call_end")
    assert "face lost" in end["reason"] and not end["held"]
    assert 38.0 <= t_end <= 41.0
    truth = run.drone.truth
    sel = (truth.t >= 28.0) & (truth.t <= t_end)
    xy = truth.states[sel, 0:2]
    assert np.linalg.norm(xy - xy[0], axis=1).max() <= 0.20
    yaw = np.degrees(np.unwrap(truth.states[sel, 8]))
    assert yaw.max() - yaw.min() >= 20.0, "the drone should turn to search"
    [fig] = call_figures(run.mission, truth)
    assert fig["min_distance_m"] >= 1.0
    assert run.result.ok and run.summary.landed and run.summary.landing_error_m <= 0.10


class GroundStation:
    """A pymavlink GCS on loopback, as a before-tick hook: heartbeats every simulated second,
    COMMAND_LONGs at given times; collects COMMAND_ACKs and STATUSTEXTs."""

    def __init__(self, commands: list[tuple[float, int, float]]) -> None:
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="development", source_system=255,
                                              source_component=190)
        self.url = f"udpout:127.0.0.1:{self.gcs.port.getsockname()[1]}"
        self.commands = sorted(commands)
        self.next_beat = 0.0
        self.heard = False
        self.acks: list[tuple[float, int, int]] = []
        self.texts: list[tuple[float, str]] = []

    def factory(self, session):
        def hook(t: float) -> None:
            while (msg := self.gcs.recv_match(blocking=False)) is not None:
                kind = msg.get_type()
                self.heard = self.heard or kind == "HEARTBEAT"
                if kind == "COMMAND_ACK":
                    self.acks.append((t, msg.command, msg.result))
                elif kind == "STATUSTEXT":
                    self.texts.append((t, msg.text))
            if not self.heard:
                return
            if t >= self.next_beat:
                mav = mavutil.mavlink
                self.gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.next_beat = t + 1.0
            while self.commands and t >= self.commands[0][0]:
                _, cmd, p1 = self.commands.pop(0)
                self.gcs.mav.command_long_send(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
            time.sleep(0.0005)  # let the bridge's reader thread take what arrived
        return hook

    def results(self, cmd: int) -> list[int]:
        return [r for _, c, r in self.acks if c == cmd]


USER_2, RTL = 31011, 20
IN_PROGRESS, ACCEPTED, DENIED = 5, 0, 2


def test_user_2_calls_and_releases_the_teacher():
    """USER_2 1 at 26 s: IN_PROGRESS, ACCEPTED once the stage is TEACHER_CALL; USER_2 0 at 50 s:
    IN_PROGRESS, ACCEPTED once the call ended; STATUSTEXTs announce both; the call ends
    "released" and the mission completes."""
    gs = GroundStation([(26.0, USER_2, 1.0), (50.0, USER_2, 0.0)])
    # an 8 s inspection (from ~19 s): the call at 26 s pre-empts it or GO_HOME (both may be, D50)
    run = fly_mission(MAIN_TREE, seed=1, setup=MissionSetup(mavlink_url=gs.url, inspect_s=8.0), before_tick=gs.factory,
                      max_time=300)
    gs.gcs.close()
    assert gs.results(USER_2) == [IN_PROGRESS, ACCEPTED, IN_PROGRESS, ACCEPTED], gs.acks
    texts = "".join(x for _, x in gs.texts)  # STATUSTEXT chunks: 50 characters each
    assert "Teacher call: started (ground)" in texts
    assert "Teacher call: ended (released)" in texts
    [(t_end, end)] = _events(run, "teacher_call_end")
    assert end["reason"] == "released" and 50.0 <= t_end <= 51.0 and end["held_s"] > 5.0
    assert run.result.ok and run.summary.landed and run.summary.landing_error_m <= 0.10


def test_user_2_is_refused_without_a_teacher_and_during_a_failsafe(lab_dir):
    """No teacher in the lab ([teacher] present = false): USER_2 1 at 20 s is DENIED with the
    reason; after a return request (22 s) the failsafe runs and USER_2 1 at 25 s is DENIED as
    the failsafe's; no call ever starts and the drone goes home."""
    (lab_dir / "no_teacher").mkdir()
    lab = lab_variant(lab_dir / "no_teacher", replace={r"^present = true$": "present = false"})
    gs = GroundStation([(20.0, USER_2, 1.0), (22.0, RTL, 0.0), (25.0, USER_2, 1.0)])
    run = fly_mission(MAIN_TREE, seed=2, lab_path=lab, setup=MissionSetup(mavlink_url=gs.url),
                      before_tick=gs.factory, max_time=300)
    gs.gcs.close()
    assert gs.results(USER_2) == [DENIED, DENIED], gs.acks
    texts = "".join(x for _, x in gs.texts)  # STATUSTEXT chunks: 50 characters each
    assert "call_teacher denied: no teacher in the lab" in texts
    assert "failsafe has priority over a teacher call" in texts
    assert "TEACHER_CALL" not in [n for _, n in run.mission.stage_log]
    assert run.mission.failsafe == "return_home" and run.summary.landed


def test_a_confused_student_calls_the_teacher_by_itself():
    """confused.toml (45 s of confusion from 8.5 s) beside the mission: a hint, then the policy's
    call at the longer limit, which the drone carries out; the mission still completes."""
    run = fly_mission(MAIN_TREE, seed=0, setup=MissionSetup(student=str(STUDENTS / "confused.toml")), max_time=300)
    kinds = [d["kind"] for _, d in _events(run, "intervention")]
    assert kinds == ["hint", "call_teacher"]
    [(t_start, start)] = _events(run, "teacher_call_start")
    assert start["source"] == "policy"
    [fig] = call_figures(run.mission, run.drone.truth)
    assert fig["held"] and fig["ok_fraction"] >= 0.90
    assert run.result.ok and run.summary.landed


def test_a_short_confusion_does_not_call_the_teacher():
    """confused_short.toml (8 s of confusion): no intervention, no call, the plain mission."""
    # an 8 s inspection: the mission still runs past the confusion (8.5-16.5 s) and the policy's limits
    run = fly_mission(MAIN_TREE, seed=0, setup=MissionSetup(student=str(STUDENTS / "confused_short.toml"), inspect_s=8.0),
                      max_time=300)
    assert _events(run, "intervention") == [] and _events(run, "teacher_call_start") == []
    assert any(d["state"] == "confused" for _, d in _events(run, "student_state"))
    assert "TEACHER_CALL" not in [n for _, n in run.mission.stage_log]
    assert run.result.ok and run.summary.landed
