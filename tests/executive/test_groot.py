"""The Groot2 live monitor (`labdrone run --groot`): a client nobody here wrote (btview) sees the tree
and its statuses, and the replies have the structure of BehaviorTree.CPP's own ``Groot2Publisher``
(behaviortreepy) on the same XML: same tree XML with the same ``_uid``/``_fullpath``, same status
buffer layout and node order, same answers to the requests both support. Loopback only; every
test starts and stops its own servers.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest
from py_trees.common import Status

from labdrone.bt.builder import build_tree
from labdrone.bt.groot_protocol import (
    Code,
    ProtocolError,
    RequestHeader,
    decode_status_buffer,
    decode_transitions,
    msgpack_pack,
    status_code,
)
from labdrone.bt.registry import NodeRegistry, Services
from labdrone.bt.skipping import SKIPPED, outcome
from labdrone.bt.xmldoc import load_document
from labdrone.executive.clock import SimClock

zmq = pytest.importorskip("zmq", reason="the Groot2 monitor needs pyzmq")
from labdrone.executive.groot_server import GrootServer, GrootUnavailable

REPO = os.path.join(os.path.dirname(__file__), "..", "..")
DEMO = os.path.join(REPO, "labdrone", "trees", "demo.xml")

# BT.CPP built-ins only, deterministic (no timers): a ReactiveSequence that runs for two ticks
# then succeeds, a skipped node, SubTrees unnamed/named/nested/repeated, remapped and autoremapped,
# ports left to their defaults, pre/post conditions, the explicit form. Tick 4 restarts the
# Sequence: the RunOnce is then skipped.
SHARED_XML = """<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="mission">
      <Script code="n := 0; a := 1"/>
      <ReactiveSequence name="guarded">
        <ScriptCondition code="a == 1"/>
        <AlwaysSuccess name="skipped_always" _skipIf="a == 1"/>
        <ForceSuccess>
          <KeepRunningUntilFailure>
            <Sequence><Script code="n += 1"/><ScriptCondition code="n &lt; 3"/></Sequence>
          </KeepRunningUntilFailure>
        </ForceSuccess>
      </ReactiveSequence>
      <SubTree ID="Check" level="{n}"/>
      <SubTree ID="Pair" name="pair" _autoremap="true"/>
      <Parallel><AlwaysSuccess/><Inverter><AlwaysFailure/></Inverter></Parallel>
      <RunOnce><AlwaysSuccess name="once"/></RunOnce>
      <Precondition if="a == 1"><AlwaysSuccess/></Precondition>
      <Action ID="AlwaysSuccess" name="explicit" _onSuccess="done := 1" _post="b := 2"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Check">
    <Fallback><ScriptCondition code="level &gt; 5"/><AlwaysSuccess/></Fallback>
  </BehaviorTree>
  <BehaviorTree ID="Pair">
    <Sequence><SubTree ID="Leaf"/><SubTree ID="Leaf" name="second"/></Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Leaf">
    <Script code="c := 3"/>
  </BehaviorTree>
</root>
"""


def free_port_pair() -> int:
    """A loopback port P with P + 1 free too (behaviortreepy's publisher binds both)."""
    for _ in range(100):
        with socket.socket() as a, socket.socket() as b:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            if port >= 65535:
                continue
            try:
                b.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
            return port
    raise RuntimeError("no free pair of consecutive loopback ports")


class Requester:
    """A bare REQ client: the request header packed by hand, as ``groot2_protocol.h`` lays it out."""

    def __init__(self, port: int, timeout_ms: int = 3000):
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.REQ)
        self.sock.setsockopt(zmq.RCVTIMEO, timeout_ms)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(f"tcp://127.0.0.1:{port}")

    def raw(self, frames: list[bytes]) -> list[bytes]:
        self.sock.send_multipart(frames)
        return self.sock.recv_multipart()

    def __call__(self, letter: str, *parts: bytes, request_id: int = 0x0A0B0C0D, protocol: int = 2) -> list[bytes]:
        return self.raw([struct.pack("<BBI", protocol, ord(letter), request_id), *parts])

    def close(self) -> None:
        self.ctx.destroy(linger=0)


@pytest.fixture
def shared_xml(tmp_path):
    path = tmp_path / "shared.xml"
    path.write_text(SHARED_XML)
    return path


@pytest.fixture
def labdrone_side(shared_xml):
    """SHARED_XML built by labdrone.bt, served by a GrootServer on a free port pair."""
    registry = NodeRegistry.builtin()
    clock = SimClock()
    tree = build_tree(load_document(shared_xml), registry=registry, services=Services(clock=clock))
    server = GrootServer(tree, registry=registry, port=0).start()
    client = Requester(server.port)
    yield tree, server, client
    client.close()
    server.stop()


@pytest.fixture
def btcpp_side():
    """SHARED_XML loaded by BehaviorTree.CPP (behaviortreepy) with its own Groot2Publisher."""
    btpy = pytest.importorskip("behaviortreepy", reason="behaviortreepy is the reference publisher")
    if not btpy.GROOT2_AVAILABLE:
        pytest.skip("behaviortreepy was built without Groot2Publisher")
    tree = btpy.BehaviorTreeFactory().create_tree_from_text(SHARED_XML, btpy.Blackboard.create())
    port = free_port_pair()
    publisher = btpy.Groot2Publisher(tree, port)
    client = Requester(port)
    yield tree, client
    client.close()
    del publisher


def tree_structure(xml: str) -> str:
    """The ``T`` XML without its TreeNodesModel, attributes sorted (BT.CPP writes ports in hash order)."""
    root = ET.fromstring(xml)
    for model in root.findall("TreeNodesModel"):
        root.remove(model)
    for el in root.iter():
        el.attrib = dict(sorted(el.attrib.items()))
        el.text = el.tail = None
    return ET.tostring(root, encoding="unicode")


def last_outcome(code: int) -> int:
    """A status byte without BT.CPP's "idle after" offset: 12 (idle, was SUCCESS) -> 2."""
    return code - 10 if code >= 10 else code


@pytest.mark.network
def test_tree_reply_has_the_structure_of_btcpps(labdrone_side, btcpp_side):
    """The ``T`` reply: the same elements, names, ``_uid``, ``_fullpath``, ports (defaults included)
    and conditions as BT.CPP's; every model we list is BT.CPP's kind with BT.CPP's port names."""
    _, _, ours = labdrone_side
    _, theirs = btcpp_side
    our_reply, their_reply = ours("T"), theirs("T")
    assert len(our_reply) == len(their_reply) == 2
    assert tree_structure(our_reply[1].decode()) == tree_structure(their_reply[1].decode())
    their_models = {el.get("ID"): el for el in ET.fromstring(their_reply[1]).find("TreeNodesModel")}
    our_models = list(ET.fromstring(our_reply[1]).find("TreeNodesModel"))
    assert {m.get("ID") for m in our_models} >= {"Sequence", "ReactiveSequence", "Script", "Parallel", "SubTree"}
    for model in our_models:
        theirs_model = their_models[model.get("ID")]
        assert model.tag == theirs_model.tag, model.get("ID")
        assert {p.get("name") for p in model} == {p.get("name") for p in theirs_model}, model.get("ID")


@pytest.mark.network
def test_status_replies_have_btcpps_layout_and_follow_the_same_run(labdrone_side, btcpp_side):
    """The ``S`` reply: 3-byte records of the same uids in the same order; before the first tick all
    IDLE; after each tick the same nodes RUNNING and the same last outcome per node, except the
    skipped node (SKIPPED here, left IDLE by BT.CPP)."""
    tree, server, ours = labdrone_side
    bt_tree, theirs = btcpp_side
    first_ours, first_theirs = decode_status_buffer(ours("S")[1]), decode_status_buffer(theirs("S")[1])
    assert [uid for uid, _ in first_ours] == [uid for uid, _ in first_theirs]
    assert len(first_ours) == 29 and sorted(uid for uid, _ in first_ours) == list(range(1, 30))
    assert {code for _, code in first_ours + first_theirs} == {0}
    skipped_uid = int(re.search(r'name="skipped_always" _uid="(\d+)"', server.tree.xml).group(1))
    roots = []
    for _ in range(5):
        their_root = bt_tree.tick_exactly_once().name
        tree.root.tick_once()
        roots.append((their_root, tree.root.status.name))
        server.after_tick(0.0)
        our_codes = dict(decode_status_buffer(ours("S")[1]))
        their_codes = dict(decode_status_buffer(theirs("S")[1]))
        assert {u for u, c in our_codes.items() if c == Code.RUNNING} == \
               {u for u, c in their_codes.items() if c == Code.RUNNING}
        for uid, code in our_codes.items():
            if uid == skipped_uid:
                assert code == Code.SKIPPED and their_codes[uid] == Code.IDLE
            else:
                assert last_outcome(code) == last_outcome(their_codes[uid]), uid
    assert roots == [("RUNNING", "RUNNING"), ("RUNNING", "RUNNING"), ("SUCCESS", "SUCCESS"),
                     ("RUNNING", "RUNNING"), ("RUNNING", "RUNNING")]


@pytest.mark.network
def test_other_requests_are_answered_as_btcpp_answers_them(labdrone_side, btcpp_side):
    """Reply header (request echoed with protocol 2, then a 16-byte UUID), errors as ``[b"error", why]``
    with BT.CPP's reasons, and the same answers to B, D, A, X, r, t and unknown requests."""
    _, _, ours = labdrone_side
    _, theirs = btcpp_side
    for side in (ours, theirs):
        head = side("T", request_id=0xDEADBEEF, protocol=1)[0]
        assert len(head) == 22 and head[:6] == struct.pack("<BBI", 2, ord("T"), 0xDEADBEEF)
    assert ours("S")[0][6:] == ours("T")[0][6:]  # one tree UUID per server
    assert ours("S")[0][6:] != theirs("S")[0][6:]

    def same(frames):
        our_reply, their_reply = ours.raw(frames), theirs.raw(frames)
        assert [len(f) for f in our_reply[:1]] == [len(f) for f in their_reply[:1]], frames
        assert our_reply[1:] == their_reply[1:], frames
        assert our_reply[0][:6] == their_reply[0][:6], frames

    def header(letter):
        return struct.pack("<BBI", 2, ord(letter), 7)
    same([b"\x02T"])                                # wrong request header
    same([header("N")])                             # a PUB notification, not a request
    same([header("Z")])                             # not recognized
    same([header("B")])                             # must be 2 parts
    same([header("r")])                             # must be 2 parts
    same([header("D")])                             # hooks dump: []
    same([header("A")])
    same([header("X")])
    same([header("t")])                             # no recording: nothing
    same([header("B"), b""])                        # no names: nil
    same([header("B"), b"Nope"])                    # unknown names are left out: nil
    same([header("r"), b"stop"])
    for side in (ours, theirs):
        started = side("r", b"start")
        assert len(started) == 2 and started[1].isdigit()
        assert side("r", b"stop") == [started[0][:1] + b"r" + started[0][2:]]


@pytest.mark.network
def test_blackboards_hold_btcpps_values(labdrone_side, btcpp_side):
    """``B`` after the same ticks: the main tree's entries have the values BT.CPP's have (MessagePack,
    decoded by the msgpack package; BT.CPP writes integers where our Script keeps floats)."""
    msgpack = pytest.importorskip("msgpack")
    tree, _, ours = labdrone_side
    bt_tree, theirs = btcpp_side
    for _ in range(3):
        bt_tree.tick_exactly_once()
        tree.root.tick_once()
    our_dump = msgpack.unpackb(ours("B", b"Main;pair;Nope")[1])
    their_dump = msgpack.unpackb(theirs("B", b"Main;pair;Nope")[1])
    assert set(our_dump) == set(their_dump) == {"Main", "pair"}
    assert our_dump["pair"] is None and their_dump["pair"] is None  # autoremapped: no entries of its own
    assert {k: float(v) for k, v in our_dump["Main"].items()} == {k: float(v) for k, v in their_dump["Main"].items()}
    assert our_dump["Main"]["n"] == 3


@pytest.mark.network
def test_hooks_and_breakpoints_are_refused_cleanly(labdrone_side):
    """I, R and U get an error reply saying why; the hook list stays empty; the server goes on."""
    _, _, ours = labdrone_side
    hook = b'{"uid": 2, "position": 0, "enabled": true, "mode": 0, "once": false, ' \
           b'"desired_status": "SUCCESS", "remove_when_done": false}'
    for letter, payload in (("I", hook), ("R", b'{"uid": 2, "position": 0}'),
                            ("U", b'{"uid": 2, "position": 0, "action": "SUCCESS", "remove_when_done": true}'),
                            ("I", b"not even JSON")):
        reply = ours(letter, payload)
        assert reply[0] == b"error" and b"not supported" in reply[1] and f"'{letter}'".encode() in reply[1]
    assert ours("D")[1] == b"[]"
    assert len(decode_status_buffer(ours("S")[1])) == 29


@pytest.mark.network
def test_transitions_are_recorded_in_clock_time(labdrone_side):
    """r start / t: each status change once, 9 bytes, µs of clock time since the start, BT.CPP codes;
    t empties the buffer; nothing is recorded after r stop."""
    tree, server, ours = labdrone_side
    server.after_tick(2.0)
    assert ours("r", b"start")[1] == b"2000000"
    tree.root.tick_once()
    server.after_tick(2.5)
    first = decode_transitions(ours("t")[1])
    assert first and {us for us, _, _ in first} == {500000}
    by_uid = {uid: code for _, uid, code in first}
    assert by_uid[1] == Code.RUNNING and Code.SKIPPED in by_uid.values()
    assert ours("t")[1] == b""
    tree.root.tick_once()
    tree.root.tick_once()
    server.after_tick(2.6)
    assert {uid for _, uid, _ in decode_transitions(ours("t")[1])} >= {1}  # the root succeeded
    ours("r", b"stop")
    tree.root.tick_once()
    server.after_tick(2.7)
    assert ours("t")[1] == b""


# A running branch halted when the condition before it turns true (the "idle after" codes).
HALTING_XML = """<root BTCPP_format="4">
  <BehaviorTree ID="Halting">
    <Sequence>
      <Script code="n := 0"/>
      <ReactiveFallback>
        <ScriptCondition code="n &gt;= 2"/>
        <KeepRunningUntilFailure><Script code="n += 1"/></KeepRunningUntilFailure>
      </ReactiveFallback>
      <AlwaysSuccess _skipIf="n == 2"/>
    </Sequence>
  </BehaviorTree>
</root>
"""


@pytest.mark.parametrize("xml", [SHARED_XML, HALTING_XML], ids=["shared", "halting"])
def test_status_codes_follow_outcome(xml, tmp_path):
    """After every tick the S buffer holds, per node, BT.CPP's code of `outcome` (SKIPPED 4), or
    10 + the code it had for a node back to IDLE; an unchanged tick hands nothing over."""
    (tmp_path / "t.xml").write_text(xml)
    registry = NodeRegistry.builtin()
    tree = build_tree(load_document(tmp_path / "t.xml"), registry=registry, services=Services(clock=SimClock()))
    server = GrootServer(tree, registry=registry)  # not started: handle() answers directly
    head = struct.pack("<BBI", 2, ord("S"), 1)
    state = {uid: (0, 0) for uid in server.tree.uids}  # (code of the outcome, byte expected)
    codes = {Status.RUNNING: 1, Status.SUCCESS: 2, Status.FAILURE: 3, Status.INVALID: 0, SKIPPED: 4}
    seen = set()
    for k in range(6):
        tree.root.tick_once()
        server.after_tick(k / 30)
        buffer = dict(decode_status_buffer(server.handle([head])[1]))
        for uid, node in zip(server.tree.uids, server.tree.nodes):
            code, byte = codes[outcome(node)], state[uid][1]
            if code != state[uid][0]:
                byte = code if code else 10 + state[uid][0]
            state[uid] = (code, byte)
            assert buffer[uid] == byte, (k, uid, node.name)
            seen.add(byte)
    assert {1, 2, 4} <= seen
    if xml is HALTING_XML:
        assert 11 in seen  # KeepRunningUntilFailure halted while RUNNING
    assert status_code(Status.INVALID, True) == Code.SKIPPED and status_code(Status.INVALID, None) == Code.IDLE
    server.after_tick(1.0)  # nothing ticked since: nothing changed, nothing handed over
    assert len(server._pending) == 0


def test_protocol_encodings():
    """Headers refuse a wrong size; status buffers decode in 3-byte records; MessagePack of the
    types a blackboard holds matches the msgpack package (its round trip)."""
    with pytest.raises(ProtocolError, match="6 bytes; got 5"):
        RequestHeader.decode(b"\x02T\x00\x00\x00")
    assert RequestHeader.decode(struct.pack("<BBI", 2, ord("S"), 9)) == RequestHeader(2, ord("S"), 9)
    with pytest.raises(ProtocolError):
        decode_status_buffer(b"\x01\x00")
    msgpack = pytest.importorskip("msgpack")
    value = {"i": 7, "neg": -3, "big": 2**40, "small": -2**40, "f": 0.25, "s": "é" * 40, "b": True,
             "n": None, "l": list(range(20)), "m": {str(k): k for k in range(20)}, "raw": b"\x00\x01"}
    assert msgpack.unpackb(msgpack_pack(value)) == value


@pytest.mark.network
def test_btview_client_sees_the_tree_and_each_tick(build, services, registry):
    """btview's own Groot2 client and session (no code of ours) read the tree — names, kinds from our
    TreeNodesModel, uids — and after each tick the statuses the tree has."""
    btview_client = pytest.importorskip("btview.client")
    from btview.model import NodeKind, NodeStatus
    from btview.session import MonitorSession

    tree = build("""
      <Sequence name="flight">
        <Scripted name="take_off" plan="RRS"/>
        <ReactiveSequence name="hold">
          <BatteryAbove name="battery" threshold="0.2"/>
          <Scripted name="hover" plan="RRS" _skipIf="false"/>
        </ReactiveSequence>
      </Sequence>""")
    services.navdata.ingest([_hovering_sample()], 0.0)
    with GrootServer(tree, registry=registry, port=0) as server:
        session = MonitorSession(btview_client.Groot2Client(port=server.port, timeout_ms=3000))
        try:
            assert session.refresh_tree(), session.last_error
            names = {n.name: n for n in session.tree.walk()}
            assert set(names) == {"flight", "take_off", "hold", "battery", "hover"}
            assert names["battery"].kind == NodeKind.CONDITION and names["hold"].kind == NodeKind.CONTROL
            assert [n.uid for n in session.tree.walk()] == [1, 2, 3, 4, 5]
            seen = []
            for _ in range(6):
                tree.root.tick_once()
                server.after_tick(0.0)
                assert session.poll(), session.last_error
                seen.append(tuple(session.status_of(names[n].uid).name for n in ("flight", "take_off", "hover")))
            assert seen[:3] == [("RUNNING", "RUNNING", "IDLE"), ("RUNNING", "RUNNING", "IDLE"),
                                ("RUNNING", "SUCCESS", "RUNNING")]
            assert seen[4] == ("SUCCESS", "SUCCESS", "SUCCESS")
            # the restarted Sequence: py_trees keeps the finished child's SUCCESS until it runs again
            assert seen[5] == ("RUNNING", "RUNNING", "SUCCESS") and session.status_of(1) == NodeStatus.RUNNING
            moves = [(t.name.split(" [")[0], t.status.name) for t in session.transitions]  # "name [ID]"
            assert moves.index(("take_off", "SUCCESS")) < moves.index(("hover", "SUCCESS"))
        finally:
            session.close()


def _hovering_sample():
    from labdrone.drone.types import ControlState, NavdataSample, StateBit

    return NavdataSample(t_capture=0.0, t_received=0.0, seq=0, state=StateBit.NAVDATA_DEMO | StateBit.FLYING,
                         control_state=ControlState.HOVERING, battery=0.8, roll=0.0, pitch=0.0, yaw=0.0,
                         altitude=1.0, vx=0.0, vy=0.0)


@pytest.mark.network
def test_a_taken_port_is_reported_and_run_exits_2(labdrone_side, capsys):
    """A second server on a taken port raises GrootUnavailable naming it; `labdrone run --groot PORT`
    on a port some other program holds exits 2 before flying, saying so."""
    from labdrone.executive.cli import main

    tree, server, _ = labdrone_side
    with pytest.raises(GrootUnavailable, match=f"127.0.0.1:{server.port}/{server.port + 1}"):
        GrootServer(tree, port=server.port).start()
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen()
    port = blocker.getsockname()[1]
    try:
        assert main(["run", DEMO, "--groot", str(port), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "--groot" in err and f"127.0.0.1:{port}" in err
    finally:
        blocker.close()


def test_groot_option_parses_a_port_or_the_default():
    """``--groot`` alone is 1667 (Groot2's default); ``--groot 0`` any free pair; 65535 is refused
    (PORT + 1 is used too)."""
    from labdrone.executive.run_command import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["t.xml"]).groot is None
    assert parser.parse_args(["t.xml", "--groot"]).groot == 1667
    assert parser.parse_args(["t.xml", "--groot", "0"]).groot == 0
    assert parser.parse_args(["t.xml", "--groot=2000", "--groot-host", "0.0.0.0"]).groot_host == "0.0.0.0"
    with pytest.raises(SystemExit):
        parser.parse_args(["t.xml", "--groot", "65535"])


@pytest.mark.slow
@pytest.mark.network
def test_btview_watches_labdrone_run_fly_the_demo():
    """`labdrone run trees/demo.xml --groot 0 --realtime` in its own process, btview's client polling
    it at 20 Hz: the tree (15 nodes, the demo's leaves) and TakeOff, Hover, Land running then
    succeeding in that order, the root running then done (the server lingers until the client has
seen the last tick); the run itself succeeds."""
    btview_client = pytest.importorskip("btview.client")
    from btview.session import MonitorSession

    proc = subprocess.Popen([sys.executable, "-m", "labdrone.executive.cli", "run", DEMO, "--groot", "0",
                             "--realtime"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        port = None
        deadline = time.monotonic() + 120
        while port is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            found = re.match(r"groot2: tcp://127\.0\.0\.1:(\d+)", line)
            if found:
                port = int(found.group(1))
        assert port is not None, proc.stderr.read()
        session = MonitorSession(btview_client.Groot2Client(port=port, timeout_ms=2000))
        try:
            assert session.refresh_tree(), session.last_error
            names = [n.name for n in session.tree.walk()]
            # 15 BT.CPP nodes: the py_trees tree has 16, Hover's _onSuccess wrapper being part of Hover
            assert len(names) == 15 and {"TakeOff", "Hover", "Land", "hover_while_healthy"} <= set(names)
            while proc.poll() is None and time.monotonic() < deadline:
                session.poll()
                time.sleep(0.05)
        finally:
            session.close()
        moves = [(t.name.split(" [")[0], t.status.name) for t in session.transitions]
        for leaf in ("TakeOff", "Hover", "Land"):
            assert (leaf, "RUNNING") in moves and (leaf, "SUCCESS") in moves, (leaf, moves)
        assert moves.index(("TakeOff", "SUCCESS")) < moves.index(("Hover", "RUNNING")) \
            < moves.index(("Hover", "SUCCESS")) < moves.index(("Land", "SUCCESS"))
        assert moves[0] == ("demo_flight", "RUNNING") and moves[-2:] == [("demo_flight", "SUCCESS"), ("Land", "SUCCESS")]
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert "success: root SUCCESS" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
