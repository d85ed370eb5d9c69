"""Benchmark: ticking a 60-node tree loaded from BT.CPP XML vs the same tree built in py_trees.

Figures (medians over repeated batches, same process, same machine):
- ``tick_xml_ms``: one tick of the tree loaded by ``labdrone.executive`` from XML;
- ``tick_direct_ms``: one tick of the same structure built directly from py_trees classes;
- ``tick_ratio``: the two above (target <= 1.3);
- ``load_xml_ms``: reading and building the 60-node XML file;
- ``runner_cycle_ms``: one cycle of the `Runner` (simulated clock, flight record scanning all 60
  nodes) around the XML tree: what the executive itself adds per tick.

The tree is memory-less (ReactiveSequence/ReactiveFallback) so every node is ticked on every
tick, and returns SUCCESS each time. Run: ``python benchmarks/bench_tree.py [--json]``.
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

from labdrone.executive.builder import load_tree
from labdrone.executive.clock import SimClock
from labdrone.executive.record import FlightRecord
from labdrone.executive.registry import NodeRegistry, Services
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


def to_py_trees(node: tuple) -> py_trees.behaviour.Behaviour:
    tag, children = node
    kids = [to_py_trees(c) for c in children]
    if tag == "ReactiveSequence":
        return py_trees.composites.Sequence(tag, memory=False, children=kids)
    if tag == "ReactiveFallback":
        return py_trees.composites.Selector(tag, memory=False, children=kids)
    if tag == "Inverter":
        return py_trees.decorators.Inverter(tag, kids[0])
    if tag == "AlwaysSuccess":
        return py_trees.behaviours.Success(tag)
    if tag == "AlwaysFailure":
        return py_trees.behaviours.Failure(tag)
    raise ValueError(f"bench spec: unknown tag {tag!r}")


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
    registry = NodeRegistry.default()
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
    direct = to_py_trees(tree_spec)
    # interleave the two measurements so drifting machine load hits both alike
    xml_ms, direct_ms = [], []
    for _ in range(3):
        xml_ms.append(per_tick_ms(loaded.root, ticks=args.ticks, batches=args.batches))
        direct_ms.append(per_tick_ms(direct, ticks=args.ticks, batches=args.batches))
    if loaded.root.status != py_trees.common.Status.SUCCESS or direct.status != py_trees.common.Status.SUCCESS:
        raise SystemExit("bench: the trees did not succeed; the spec is wrong")
    cycles = []
    for _ in range(args.batches):
        forever = py_trees.decorators.SuccessIsRunning("forever", loaded.root)  # keep the runner going
        services = Services(clock=SimClock())
        record = FlightRecord(forever, keep=False)
        runner = Runner(forever, services=services, max_time=(args.ticks - 1) / 30.0, record=record)
        t0 = time.perf_counter()
        result = runner.run()
        cycles.append((time.perf_counter() - t0) / result.ticks * 1e3)
        forever.children.clear()
        loaded.root.parent = None
    figures = {
        "nodes": n,
        "tick_xml_ms": statistics.median(xml_ms),
        "tick_direct_ms": statistics.median(direct_ms),
        "tick_ratio": statistics.median(xml_ms) / statistics.median(direct_ms),
        "load_xml_ms": statistics.median(loads),
        "runner_cycle_ms": statistics.median(cycles),
    }
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"tree of {n} nodes (every node ticked each tick)")
        print(f"  tick, loaded from XML : {figures['tick_xml_ms']:.4f} ms (median)")
        print(f"  tick, built in py_trees: {figures['tick_direct_ms']:.4f} ms (median)")
        print(f"  ratio XML / direct     : {figures['tick_ratio']:.3f}  (target <= 1.3)")
        print(f"  XML load + build       : {figures['load_xml_ms']:.3f} ms (median of 30)")
        print(f"  runner cycle (tick + record of 60 nodes): {figures['runner_cycle_ms']:.4f} ms (median)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
