"""The teacher service: the policy's actions reach the blackboard, the ground station and the lab
server; a call's end takes every request off; without a teacher a call is refused (no sockets
beyond loopback UDP, a stub drone)."""

from __future__ import annotations

import json
import socket

import pytest

from labdrone.behaviours import NavdataCache
from labdrone.bt import Blackboard
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock
from labdrone.executive.lab_server import LabServerSink
from labdrone.executive.mission import MissionContext, MissionOptions
from labdrone.executive.teacher import TeacherService
from labdrone.estimation.intervention import InterventionPolicy
from labdrone.lab import default_lab_path, load_lab
from labdrone.lab.interventions import InterventionsConfig, LabServerTarget


class _Bridge:
    def __init__(self):
        self.texts = []

    def status_text(self, severity, text):
        self.texts.append(text)

    def poll_commands(self):
        return []

    def publish(self, snapshot):
        pass


def _service(tmp_path, *, present=True, target=None):
    lab = load_lab(default_lab_path())
    ctx = MissionContext(lab=lab, drone=StubDrone(), clock=SimClock(), navdata=NavdataCache(),
                         options=MissionOptions(instrument=lab.instruments[0].name, inspect_s=5.0), bridge=_Bridge())
    ctx.blackboard = Blackboard()
    cfg = InterventionsConfig(hint_confused_s=2.0, call_confused_s=4.0, min_interval_s=1.0)
    server = LabServerSink(target or LabServerTarget("file", path=tmp_path / "server.jsonl"))
    svc = TeacherService(context=ctx, policy=InterventionPolicy(cfg), present=present, server=server)
    ctx.teacher = svc
    return ctx, svc


def _confused(ctx, svc, t0, t1, dt=0.1):
    t = t0
    while t < t1:
        ctx.blackboard.set("student_state", "confused")
        svc.before_tick(t)
        t += dt


def test_policy_actions_reach_blackboard_ground_and_server(tmp_path):
    """4 s of confusion: a hint at 2 s, the call at 4 s: blackboard entries (their times),
    student_needs_help, one STATUSTEXT and one JSON line each, two record events."""
    ctx, svc = _service(tmp_path)
    _confused(ctx, svc, 0.0, 4.05)
    bb = ctx.blackboard
    assert bb.get("intervention_hint") == pytest.approx(2.0) and bb.get("intervention_call_teacher") == pytest.approx(4.0)
    assert bb.get("student_needs_help") is True
    assert [t for t in ctx.bridge.texts if t.startswith("Intervention")] == [
        "Intervention hint: confused for 2 s (>= 2 s): a hint",
        "Intervention call_teacher: confused for 4 s (>= 4 s): calling the teacher"]
    svc.close()
    lines = [json.loads(s) for s in (tmp_path / "server.jsonl").read_text().splitlines()]
    assert [(x["type"], x["kind"], x["state"]) for x in lines] == [("intervention", "hint", "confused"),
                                                                  ("intervention", "call_teacher", "confused")]
    assert [k for _, k, _ in ctx.log.events] == ["intervention", "intervention"]
    assert svc.requested_by() == "policy"


def test_ending_a_call_takes_every_request_off(tmp_path):
    """Ground call + policy call + ground release on the blackboard; the call begins, ends: all
    three entries are gone, the call is recorded with its reason, and announced."""
    ctx, svc = _service(tmp_path)
    bb = ctx.blackboard
    for key in ("ground_call_teacher", "intervention_call_teacher", "ground_release_teacher"):
        bb.set(key, 1.0)
    call = svc.begin_call(2.0)
    assert call.source == "ground" and svc.released()
    svc.end_call(5.0, "released")
    assert not any(bb.contains(k) for k in ("ground_call_teacher", "intervention_call_teacher",
                                              "ground_release_teacher"))
    assert svc.call is None and svc.log.calls[0].reason == "released" and svc.log.calls[0].t_end == 5.0
    assert ctx.bridge.texts[-1] == "Teacher call: ended (released)"
    svc.close()
    events = [json.loads(s)["event"] for s in (tmp_path / "server.jsonl").read_text().splitlines()]
    assert events == ["start", "end"]


def test_no_teacher_in_the_lab_refuses_the_policys_call(tmp_path):
    """present = false: the hint still goes, the call is refused (no entry), with the reason."""
    ctx, svc = _service(tmp_path, present=False)
    _confused(ctx, svc, 0.0, 4.05)
    assert ctx.blackboard.contains("intervention_hint") and not ctx.blackboard.contains("intervention_call_teacher")
    assert ("intervention_refused", {"kind": "call_teacher", "why": "no teacher in the lab"}) in [
        (k, v) for _, k, v in ctx.log.events]
    svc.close()


def test_the_lab_server_over_udp(tmp_path):
    """udp://HOST:PORT: one datagram a JSON line."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    ctx, svc = _service(tmp_path, target=LabServerTarget("udp", host="127.0.0.1", port=rx.getsockname()[1]))
    svc.student_asks(1.5)
    msg = json.loads(rx.recv(4096).decode())
    assert msg == {"type": "intervention", "t": 1.5, "kind": "call_teacher", "state": "request", "sustained_s": 0.0,
                   "reason": "the student asked for the teacher"}
    assert svc.requested_by() == "student"
    svc.close()
    rx.close()


def test_an_unreachable_tcp_server_never_raises(tmp_path):
    """tcp to a closed port: the send fails, is counted and noted in the record, the tick goes on."""
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    ctx, svc = _service(tmp_path, target=LabServerTarget("tcp", host="127.0.0.1", port=port))
    svc.student_asks(0.0)
    assert svc.server.errors == 1 and "tcp://127.0.0.1" in svc.server.last_error
    assert any(k == "lab_server_error" for _, k, _ in ctx.log.events)
    svc.close()
