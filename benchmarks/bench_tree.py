"""Benchmark: ticking trees loaded from BT.CPP XML vs the same trees built by hand.

Both sides use the same node classes (our `Leaf` subclasses — `AlwaysSuccess`, `AlwaysFailure`,
`BatteryAbove`, `ScriptAction` — and the same py_trees composites/decorators, or ours where the
builder uses ours), so a ratio measures what loading from XML adds per tick (wrappers, bindings,
scopes), not the difference between our leaves and py_trees' ``Success``/``Failure``.

Figures (medians over repeated, interleaved batches, same process):
- plain tree (60 nodes: ReactiveSequence/ReactiveFallback/Inverter over literal leaves):
  ``tick_xml_ms``, ``tick_direct_ms``, ``tick_ratio`` (target <= 1.3);
- ported tree (typed ports bound to ``{key}`` read every tick, a ``SubTree`` with remapping, a
  ``Precondition``, a ``Script``): ``ported_tick_xml_ms``, ``ported_tick_direct_ms``,
  ``ported_tick_ratio``;
- ``load_xml_ms``: reading and building the 60-node XML file;
- ``runner_cycle_ms``: one cycle of the `Runner` (simulated clock, flight record scanning all 60
  nodes) around the XML tree: what the executive itself adds per tick;
- the Groot2 monitor (`GrootServer`, ``labdrone run --groot``) on that cycle, batches interleaved:
  ``groot_off_cycle_ms`` (no server), ``groot_on_cycle_ms`` (server, no client),
  ``groot_polled_cycle_ms`` (a client process asking for the statuses at 100 Hz, ten times btview's
  default rate; ``groot_polls`` requests in all), ``groot_overhead`` and ``groot_polled_overhead`` (median over neighbouring batches of on / off - 1,
  goal <= 0.05);
  and the parts: ``groot_hook_us`` (the after-tick hook when no status changed: the tick's cost;
  ``groot_hook_share`` = that / the cycle without server, the steadiest figure on a loaded machine),
  ``groot_hook_changed_us`` (every node changed: the hand-over), ``groot_apply_us`` (the server
  thread turning one changed probe into the status buffer), ``groot_reply_us`` (one ``S`` request
  answered, loopback round trip included).

The trees are memory-less (Reactive*) so every node is ticked on every tick, and return SUCCESS
each time. Run: ``python benchmarks/bench_tree.py [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import py_trees
from py_trees.common import Status

from labdrone.behaviours import BatteryAbove, NavdataCache
from labdrone.behaviours.registry import MissionServices, drone_registry
from labdrone.bt import Blackboard, PortValues
from labdrone.bt.builder import load_tree
from labdrone.bt.decorators import Precondition, SubTree
from labdrone.bt.leaves import AlwaysFailure, AlwaysSuccess, ScriptAction
from labdrone.bt.ports import parse_binding
from labdrone.bt.registry import NodeRegistry
from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.executive.clock import SimClock
from labdrone.executive.record import FlightRecord
from labdrone.executive.runner import Runner

N_NODES = 60


def spec(n_nodes: int = N_NODES) -> tuple:
    """(tag, children) nested tuples: a ReactiveSequence of ReactiveFallback branches."""
    branches = []
    used = 1  # the root
    while used < n_nodes:
        room = n_nodes - used
        if room < 5:  # top up with plain leaves under the root
            branches.extend([("AlwaysSuccess", ())] * room)
            used += room
            break
        n_success = min(5, room - 5)
        inner = ("ReactiveSequence", tuple([("AlwaysSuccess", ())] * n_success)) if n_success else ("AlwaysSuccess", ())
        branch = ("ReactiveFallback", (("Inverter", (("AlwaysSuccess", ()),)), ("AlwaysFailure", ()), inner))
        branches.append(branch)
        used += 4 + (1 + n_success if n_success else 1)
    return ("ReactiveSequence", tuple(branches))


def count(node: tuple) -> int:
    return 1 + sum(count(c) for c in node[1])


def to_xml(node: tuple, indent: str = "    ") -> str:
    tag, children = node
    if not children:
        return f"{indent}<{tag}/>\n"
    inner = "".join(to_xml(c, indent + "  ") for c in children)
    return f"{indent}<{tag}>\n{inner}{indent}</{tag}>\n"


def _ports(specs: tuple, bb: Blackboard | None = None, **texts: str) -> PortValues:
    """Port bindings as the builder makes them (defaults, then the given texts) in scope ``bb``."""
    by_name = {p.name: p for p in specs}
    bindings = {p.name: parse_binding(p, p.default) for p in specs if p.has_default}
    bindings.update({k: parse_binding(by_name[k], v) for k, v in texts.items()})
    return PortValues(by_name, bindings, bb if bb is not None else Blackboard())


def to_direct(node: tuple) -> py_trees.behaviour.Behaviour:
    """The plain tree built by hand: py_trees composites, our leaf classes (as the builder uses)."""
    tag, children = node
    kids = [to_direct(c) for c in children]
    if tag == "ReactiveSequence":
        return py_trees.composites.Sequence(tag, memory=False, children=kids)
    if tag == "ReactiveFallback":
        return py_trees.composites.Selector(tag, memory=False, children=kids)
    if tag == "Inverter":
        return py_trees.decorators.Inverter(tag, kids[0])
    if tag == "AlwaysSuccess":
        return AlwaysSuccess(tag, ports=_ports(AlwaysSuccess.PORTS))
    if tag == "AlwaysFailure":
        return AlwaysFailure(tag, ports=_ports(AlwaysFailure.PORTS))
    raise ValueError(f"bench spec: unknown tag {tag!r}")


PORTED_XML = """<root BTCPP_format="4" main_tree_to_execute="Ported">
  <BehaviorTree ID="Ported">
    <ReactiveSequence>
      <Script code="count := 1"/>
      <BatteryAbove threshold="{min_battery}"/>
      <SubTree ID="Check" level="{min_battery}"/>
      <Precondition if="armed" else="FAILURE"><AlwaysSuccess/></Precondition>
      <ReactiveFallback><AlwaysFailure/><BatteryAbove threshold="{min_battery}"/></ReactiveFallback>
    </ReactiveSequence>
  </BehaviorTree>
  <BehaviorTree ID="Check">
    <ReactiveSequence><BatteryAbove threshold="{level}"/><AlwaysSuccess/></ReactiveSequence>
  </BehaviorTree>
</root>
"""


def _navdata() -> NavdataCache:
    """A cache holding one hovering sample at 80 % battery (BatteryAbove reads it every tick)."""
    cache = NavdataCache()
    cache.ingest([NavdataSample(t_capture=0.0, t_received=0.0, seq=0, state=StateBit.NAVDATA_DEMO | StateBit.FLYING,
                                control_state=ControlState.HOVERING, battery=0.8, roll=0.0, pitch=0.0, yaw=0.0,
                                altitude=1.0, vx=0.0, vy=0.0)], 0.0)
    return cache


def _entries(bb: Blackboard) -> None:
    bb.set("min_battery", "0.3")  # a string entry, converted by the float port on every read
    bb.set("armed", True)


def ported_direct(navdata: NavdataCache) -> py_trees.behaviour.Behaviour:
    """`PORTED_XML` built by hand from the same classes the builder uses."""
    root_bb = Blackboard()
    _entries(root_bb)

    precondition_ports = drone_registry().get("Precondition").ports

    def battery(bb: Blackboard, key: str) -> BatteryAbove:
        return BatteryAbove("BatteryAbove", ports=_ports(BatteryAbove.PORTS, bb, threshold="{" + key + "}"), navdata=navdata)

    sub_bb = Blackboard(parent=root_bb, remap={"level": "min_battery"})
    check = SubTree("Check", py_trees.composites.Sequence("ReactiveSequence", memory=False, children=[
        battery(sub_bb, "level"), AlwaysSuccess("AlwaysSuccess", ports=_ports(AlwaysSuccess.PORTS, sub_bb))]),
        tree_id="Check", blackboard=sub_bb)
    pre = Precondition("Precondition", AlwaysSuccess("AlwaysSuccess", ports=_ports(AlwaysSuccess.PORTS, root_bb)),
                       ports=_ports(precondition_ports, root_bb, **{"if": "armed", "else": "FAILURE"}))
    fallback = py_trees.composites.Selector("ReactiveFallback", memory=False, children=[
        AlwaysFailure("AlwaysFailure", ports=_ports(AlwaysFailure.PORTS, root_bb)), battery(root_bb, "min_battery")])
    return py_trees.composites.Sequence("ReactiveSequence", memory=False, children=[
        ScriptAction("Script", ports=_ports(ScriptAction.PORTS, root_bb, code="count := 1")),
        battery(root_bb, "min_battery"), check, pre, fallback])


def per_tick_ms(root: py_trees.behaviour.Behaviour, *, ticks: int, batches: int) -> float:
    for _ in range(200):  # warm-up
        root.tick_once()
    samples = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(ticks):
            root.tick_once()
        samples.append((time.perf_counter() - t0) / ticks * 1e3)
    return statistics.median(samples)


def _cycle_ms(root: py_trees.behaviour.Behaviour, *, ticks: int, after_tick: list) -> float:
    """One `Runner` cycle (ms) around ``root`` with the flight record and the given after-tick hooks."""
    forever = py_trees.decorators.SuccessIsRunning("forever", root)  # keep the runner going
    record = FlightRecord(forever, keep=False)  # no drone: no navdata wait, no failsafe landing
    runner = Runner(forever, services=MissionServices(clock=SimClock()), max_time=(ticks - 1) / 30.0,
                    record=record, after_tick=after_tick)
    t0 = time.perf_counter()
    result = runner.run()
    elapsed = (time.perf_counter() - t0) / result.ticks * 1e3
    forever.children.clear()
    root.parent = None
    return elapsed


# The client of the "polled" figures: another process, as Groot2 or btview would be. It asks for
# the statuses at 100 Hz while its stdin says "go", pauses on "stop", ends on "quit".
_POLLER = r"""
import select, sys, time, zmq
sock = zmq.Context().socket(zmq.REQ)
sock.connect(sys.argv[1])
header, polling = bytes((2, ord("S"), 0, 0, 0, 0)), False
while True:
    if select.select([sys.stdin], [], [], 0 if polling else None)[0]:
        line = sys.stdin.readline().strip()
        if line in ("", "quit"):
            break
        polling = line == "go"
        print("ok", flush=True)
        continue
    sock.send(header)
    sock.recv_multipart()
    time.sleep(0.01)
"""


def groot_figures(loaded, registry: NodeRegistry, *, ticks: int, batches: int) -> dict:
    """The Groot2 monitor's cost per tick: server off / on / polled, and its parts (see the module doc)."""
    import subprocess

    import zmq

    from labdrone.bt.groot_protocol import StatusBook, StatusProbe
    from labdrone.executive.groot_server import GrootServer

    server = GrootServer(loaded, registry=registry, port=0).start()
    poller = subprocess.Popen([sys.executable, "-c", _POLLER, server.endpoint], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)

    def tell(word: str) -> None:
        poller.stdin.write(word + "\n")
        poller.stdin.flush()
        poller.stdout.readline()  # "ok": the poller has switched

    off, on, polled = [], [], []
    try:
        for _ in range(3 * batches):  # a ~5 % difference needs many short interleaved batches here
            off.append(_cycle_ms(loaded.root, ticks=ticks, after_tick=[]))
            on.append(_cycle_ms(loaded.root, ticks=ticks, after_tick=[server.after_tick]))
            tell("go")
            polled.append(_cycle_ms(loaded.root, ticks=ticks, after_tick=[server.after_tick]))
            tell("stop")
        requests_polled = server.requests
        n_hook = 20000
        t0 = time.perf_counter()
        for _ in range(n_hook):
            server.after_tick(0.0)  # nothing ticked: nothing changed
        hook_us = (time.perf_counter() - t0) / n_hook * 1e6
        ctx = zmq.Context()
        sock = ctx.socket(zmq.REQ)
        sock.connect(server.endpoint)
        replies_us = []
        for _ in range(200):
            t0 = time.perf_counter()
            sock.send(bytes((2, ord("S"), 0, 0, 0, 0)))
            sock.recv_multipart()
            replies_us.append((time.perf_counter() - t0) * 1e6)
        ctx.destroy(linger=0)
    finally:
        poller.communicate("quit\n", timeout=10)
        server.stop(linger_s=0.0)
    # every node changing on every tick: the hand-over (tick thread; no client watching, as when
    # nobody has asked yet: a client polling at 10 Hz keeps the slot to a few entries) and the
    # encoding (server thread)
    idle_server = GrootServer(loaded, registry=registry)
    nodes = idle_server.tree.nodes
    flips = (Status.SUCCESS, Status.RUNNING)
    n_flip = 1000
    t_hook = 0.0
    for k in range(n_flip):
        for node in nodes:
            node.status = flips[k % 2]
        t0 = time.perf_counter()
        idle_server.after_tick(k / 30.0)
        t_hook += time.perf_counter() - t0
    probe, book = StatusProbe(nodes), StatusBook(idle_server.tree.uids)
    captured = []
    for k in range(n_flip):
        for node in nodes:
            node.status = flips[k % 2]
        captured.append(probe.capture())
    t0 = time.perf_counter()
    for k, one in enumerate(captured):
        book.apply(k / 30.0, one)
    apply_us = (time.perf_counter() - t0) / n_flip * 1e6
    for node in nodes:
        node.status = Status.INVALID
    off_ms, on_ms, polled_ms = (statistics.median(x) for x in (off, on, polled))
    return {
        "groot_off_cycle_ms": off_ms,
        "groot_on_cycle_ms": on_ms,
        "groot_polled_cycle_ms": polled_ms,
        # ratios of neighbouring batches first: they share the machine's load of the moment
        "groot_overhead": statistics.median(b / a for a, b in zip(off, on)) - 1.0,
        "groot_polled_overhead": statistics.median(c / a for a, c in zip(off, polled)) - 1.0,
        "groot_hook_us": hook_us,
        "groot_hook_share": hook_us / (off_ms * 1e3),
        "groot_hook_changed_us": t_hook / n_flip * 1e6,
        "groot_apply_us": apply_us,
        "groot_reply_us": statistics.median(replies_us),
        "groot_polls": requests_polled,
    }


def main(argv: list[str] | None = None) -> int:
    cv2.setNumThreads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object figure -> value")
    parser.add_argument("--ticks", type=int, default=500)
    parser.add_argument("--batches", type=int, default=15)
    args = parser.parse_args(argv)

    tree_spec = spec()
    n = count(tree_spec)
    xml = f'<root BTCPP_format="4">\n  <BehaviorTree ID="Bench">\n{to_xml(tree_spec)}  </BehaviorTree>\n</root>\n'
    registry = drone_registry()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench60.xml"
        path.write_text(xml)
        loads = []
        for _ in range(30):
            t0 = time.perf_counter()
            loaded = load_tree(path, registry=registry)
            loads.append((time.perf_counter() - t0) * 1e3)
    if loaded.node_count() != n:
        raise SystemExit(f"bench: loaded {loaded.node_count()} nodes, expected {n}")
    direct = to_direct(tree_spec)
    navdata = _navdata()
    with tempfile.TemporaryDirectory() as tmp:
        ported_path = Path(tmp) / "ported.xml"
        ported_path.write_text(PORTED_XML)
        ported = load_tree(ported_path, registry=registry, services=MissionServices(clock=SimClock(), navdata=navdata))
    _entries(ported.blackboard)
    ported_by_hand = ported_direct(navdata)
    if ported.node_count() != sum(1 for _ in ported_by_hand.iterate()):
        raise SystemExit(f"bench: ported tree has {ported.node_count()} nodes loaded, "
                         f"{sum(1 for _ in ported_by_hand.iterate())} by hand")
    # interleave the measurements so drifting machine load hits every side alike
    xml_ms, direct_ms, pxml_ms, pdirect_ms = [], [], [], []
    for _ in range(3):
        xml_ms.append(per_tick_ms(loaded.root, ticks=args.ticks, batches=args.batches))
        direct_ms.append(per_tick_ms(direct, ticks=args.ticks, batches=args.batches))
        pxml_ms.append(per_tick_ms(ported.root, ticks=args.ticks, batches=args.batches))
        pdirect_ms.append(per_tick_ms(ported_by_hand, ticks=args.ticks, batches=args.batches))
    for label, root in (("plain XML", loaded.root), ("plain direct", direct), ("ported XML", ported.root),
                        ("ported direct", ported_by_hand)):
        if root.status != Status.SUCCESS:
            raise SystemExit(f"bench: the {label} tree ended {root.status.name}, not SUCCESS; the spec is wrong")
    cycles = []
    for _ in range(args.batches):
        forever = py_trees.decorators.SuccessIsRunning("forever", loaded.root)  # keep the runner going
        services = MissionServices(clock=SimClock())
        record = FlightRecord(forever, keep=False)  # no drone: no navdata wait, no failsafe landing
        runner = Runner(forever, services=services, max_time=(args.ticks - 1) / 30.0, record=record)
        t0 = time.perf_counter()
        result = runner.run()
        cycles.append((time.perf_counter() - t0) / result.ticks * 1e3)
        forever.children.clear()
        loaded.root.parent = None
    figures_groot = groot_figures(loaded, registry, ticks=args.ticks, batches=args.batches)
    figures = {
        "nodes": n,
        "tick_xml_ms": statistics.median(xml_ms),
        "tick_direct_ms": statistics.median(direct_ms),
        "tick_ratio": statistics.median(xml_ms) / statistics.median(direct_ms),
        "ported_nodes": ported.node_count(),
        "ported_tick_xml_ms": statistics.median(pxml_ms),
        "ported_tick_direct_ms": statistics.median(pdirect_ms),
        "ported_tick_ratio": statistics.median(pxml_ms) / statistics.median(pdirect_ms),
        "load_xml_ms": statistics.median(loads),
        "runner_cycle_ms": statistics.median(cycles),
        **figures_groot,
    }
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"plain tree of {n} nodes (every node ticked each tick; same node classes both sides)")
        print(f"  tick, loaded from XML  : {figures['tick_xml_ms']:.4f} ms (median)")
        print(f"  tick, built by hand    : {figures['tick_direct_ms']:.4f} ms (median)")
        print(f"  ratio XML / by hand    : {figures['tick_ratio']:.3f}  (target <= 1.3)")
        print(f"ported tree of {figures['ported_nodes']} nodes ({{key}} ports, SubTree remap, Precondition, Script)")
        print(f"  tick, loaded from XML  : {figures['ported_tick_xml_ms']:.4f} ms (median)")
        print(f"  tick, built by hand    : {figures['ported_tick_direct_ms']:.4f} ms (median)")
        print(f"  ratio XML / by hand    : {figures['ported_tick_ratio']:.3f}  (target <= 1.3)")
        print(f"  XML load + build       : {figures['load_xml_ms']:.3f} ms (median of 30)")
        print(f"  runner cycle (tick + record of 60 nodes): {figures['runner_cycle_ms']:.4f} ms (median)")
        print("Groot2 monitor on the runner cycle (interleaved batches: medians; % from neighbouring pairs)")
        print(f"  no server              : {figures['groot_off_cycle_ms']:.4f} ms")
        print(f"  server, no client      : {figures['groot_on_cycle_ms']:.4f} ms  "
              f"({figures['groot_overhead'] * 100:+.1f} %, goal <= +5 %)")
        print(f"  server, polled at 100 Hz: {figures['groot_polled_cycle_ms']:.4f} ms  "
              f"({figures['groot_polled_overhead'] * 100:+.1f} %, {figures['groot_polls']} requests)")
        print(f"  after-tick hook        : {figures['groot_hook_us']:.2f} us unchanged "
              f"({figures['groot_hook_share'] * 100:.1f} % of the cycle), "
              f"{figures['groot_hook_changed_us']:.2f} us every node changed")
        print(f"  server thread          : {figures['groot_apply_us']:.1f} us a changed probe, "
              f"{figures['groot_reply_us']:.0f} us an S request (round trip)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
