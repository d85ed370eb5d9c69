"""Declarations of the BehaviorTree.CPP v4 control nodes and decorators (docs/bt_mapping.md).

Each is a py_trees composite or decorator of `controls.py`, `parallel.py` or `decorators.py`
with BT.CPP's tick (SKIPPED included, `skipping.py`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from py_trees.behaviour import Behaviour

from . import controls, decorators, parallel
from .ports import PortSpec, PortValues
from .registry import NodeDecl

__all__ = ["BUILTIN_DECLS"]


def _control(node_id: str, description: str, build: Any, *, ports: tuple[PortSpec, ...] = (),
             services: tuple[str, ...] = (), min_children: int = 1, max_children: int = -1) -> NodeDecl:
    return NodeDecl(node_id, "Control", ports, services, description, build, min_children, max_children)


def _decorator(node_id: str, description: str, build: Any, *, ports: tuple[PortSpec, ...] = (),
               services: tuple[str, ...] = ()) -> NodeDecl:
    return NodeDecl(node_id, "Decorator", ports, services, description, build, 1, 1)


Svc = Mapping[str, Any]


def _ordered(cls: Any, *, memory: bool) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        return cls(name, children, memory=memory)
    return build


def _plain(cls: Any) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        return cls(name, children)
    return build


def _counted(cls: Any) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        parallel.check_thresholds(ports, cls.THRESHOLD_PORTS, len(children))
        return cls(name, children, ports)
    return build


def _wrap(cls: Any) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        return cls(name, children[0])
    return build


def _ported(cls: Any, *, clock: bool = False) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        if clock:
            return cls(name, children[0], ports=ports, clock=svc["clock"])
        return cls(name, children[0], ports=ports)
    return build


def _switch(n_cases: int) -> Any:
    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
        return controls.Switch(name, children, ports, n_cases=n_cases)
    return build


def _switch_decl(n_cases: int) -> NodeDecl:
    ports = (PortSpec("variable", "any", description="value to compare, usually {key}"),) + tuple(
        PortSpec(f"case_{i}", "str", description=f"value selecting child {i}") for i in range(1, n_cases + 1))
    return _control(f"Switch{n_cases}", f"Ticks the child whose case_i equals variable, else the last of "
                    f"{n_cases + 1} children", _switch(n_cases), ports=ports, min_children=n_cases + 1,
                    max_children=n_cases + 1)


def _precondition(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
    return decorators.Precondition(name, children[0], ports=ports)


def _run_once(name: str, children: list[Behaviour], ports: PortValues, svc: Svc) -> Behaviour:
    return decorators.RunOnce(name, children[0], ports=ports)


_COUNT = "int"

BUILTIN_DECLS: tuple[NodeDecl, ...] = (
    _control("Sequence", "Ticks children in order; resumes at a RUNNING child; a FAILURE restarts it",
             _ordered(controls.Sequence, memory=True)),
    _control("SequenceWithMemory", "Like Sequence, but after a FAILURE resumes at the failed child",
             _plain(controls.SequenceWithMemory)),
    _control("ReactiveSequence", "Re-ticks every child from the first on every tick",
             _ordered(controls.Sequence, memory=False)),
    _control("Fallback", "Ticks children in order until one does not fail; resumes at a RUNNING child",
             _ordered(controls.Selector, memory=True)),
    _control("ReactiveFallback", "Re-ticks every child from the first on every tick until one does not fail",
             _ordered(controls.Selector, memory=False)),
    _control("Parallel", "Ticks all unfinished children; SUCCESS/FAILURE by counts",
             _counted(parallel.ParallelCounts),
             ports=(PortSpec("success_count", _COUNT, default="-1",
                             description="children that must succeed (-1: all)"),
                    PortSpec("failure_count", _COUNT, default="1",
                             description="failures that make the node fail (-1: all)"))),
    _control("ParallelAll", "Runs every child to completion; FAILURE if max_failures of them failed",
             _counted(parallel.ParallelAll),
             ports=(PortSpec("max_failures", _COUNT, default="1",
                             description="failures that make the node fail (-1: all)"),)),
    _control("IfThenElse", "If the first child succeeds tick the second, else the third",
             _plain(controls.IfThenElse), min_children=2, max_children=3),
    _control("WhileDoElse", "Re-checks the first child every tick: SUCCESS ticks the second, FAILURE the third",
             _plain(controls.WhileDoElse), min_children=2, max_children=3),
    *(_switch_decl(n) for n in range(2, 7)),
    _decorator("Inverter", "SUCCESS <-> FAILURE; RUNNING unchanged", _wrap(decorators.Inverter)),
    _decorator("ForceSuccess", "FAILURE becomes SUCCESS; RUNNING unchanged",
               _wrap(decorators.ForceSuccess)),
    _decorator("ForceFailure", "SUCCESS becomes FAILURE; RUNNING unchanged",
               _wrap(decorators.ForceFailure)),
    _decorator("KeepRunningUntilFailure", "SUCCESS becomes RUNNING (the child restarts); FAILURE ends it",
               _wrap(decorators.KeepRunningUntilFailure)),
    _decorator("Repeat", "Runs the child num_cycles times while it succeeds (one run per tick)",
               _ported(decorators.Repeat),
               ports=(PortSpec("num_cycles", _COUNT, minimum=-1,
                              description="number of successful runs (-1: forever)"),)),
    _decorator("RetryUntilSuccessful", "Runs the child again after a FAILURE, up to num_attempts runs",
               _ported(decorators.Retry),
               ports=(PortSpec("num_attempts", _COUNT, minimum=-1,
                              description="maximum number of runs (-1: forever)"),)),
    _decorator("Timeout", "FAILURE, halting the child, if it runs longer than msec",
               _ported(decorators.Timeout, clock=True), services=("clock",),
               ports=(PortSpec("msec", "msec", description="time limit (ms)"),)),
    _decorator("Delay", "Waits delay_msec, then ticks the child",
               _ported(decorators.Delay, clock=True), services=("clock",),
               ports=(PortSpec("delay_msec", "msec", description="delay before the child starts (ms)"),)),
    _decorator("RunOnce", "Runs the child once; afterwards skipped (then_skip) or its final status",
               _run_once,
               ports=(PortSpec("then_skip", "bool", default="true",
                               description="after the first run: skip (true) or repeat the status (false)"),)),
    _decorator("Precondition", "Ticks the child only if the script `if` is true when it starts, else returns `else`",
               _precondition,
               ports=(PortSpec("if", "str", description="condition script, e.g. \"battery > 0.3\""),
                      PortSpec("else", "enum", default="FAILURE", choices=("SUCCESS", "FAILURE", "RUNNING", "SKIPPED"),
                               description="status returned when the condition is false"))),
)
