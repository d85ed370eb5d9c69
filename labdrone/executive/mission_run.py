"""Fly a mission tree programmatically (tests, the campaign benchmark): what ``labdrone run`` does,
without the CLI, returning the run result, the summary and the live session objects.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.blackboard import Blackboard
from labdrone.bt.builder import BuiltTree, load_tree
from labdrone.bt.registry import NodeRegistry

from .mission_record import MissionSummary, settle, summarise, write_record
from .mission_session import MissionSetup, mission_entries
from .record import FlightRecord
from .runner import Runner, RunResult
from .session import Session, open_session

__all__ = ["MissionRun", "fly_mission"]


@dataclass(frozen=True, eq=False)
class MissionRun:
    """A finished flight: runner result, mission summary, and the session (drone, mission context)."""

    result: RunResult
    summary: MissionSummary
    session: Session
    tree: BuiltTree

    @property
    def mission(self) -> Any:
        return self.session.services.mission

    @property
    def drone(self) -> Any:
        return self.session.services.drone


def fly_mission(tree_path: str, *, seed: int = 0, drone: str = "sim", lab_path: str | None = None,
                setup: MissionSetup | None = None, entries: Mapping[str, Any] | None = None,
                tree_id: str | None = None, max_time: float | None = 400.0, record: str | None = None,
                before_tick: Callable[[Session], Callable[[float], None]] | None = None) -> MissionRun:
    """Fly ``tree_path`` on a simulated drone and summarise it.

    Parameters
    ----------
    entries : mapping
        Root blackboard entries written after the mission's own (override them).
    before_tick : callable, optional
        ``f(session) -> hook``: an extra before-tick hook (tests use it to act as a ground station
        or a scripted fault), run after the mission's.
    record : str, optional
        Flight record directory.
    """
    setup = setup or MissionSetup()
    if record is not None:
        os.makedirs(record, exist_ok=True)
        setup = dataclasses.replace(setup, tlog_path=os.path.join(record, "telemetry.tlog"))
    session = open_session(drone, seed=seed, lab_path=lab_path, mission=setup)
    services = session.services
    mission = services.mission
    blackboard = Blackboard()
    mission.blackboard = blackboard
    for key, value in {**mission_entries(mission), **(entries or {})}.items():
        blackboard.set(key, value)
    stream = open(os.path.join(record, "flight_record.jsonl"), "w", encoding="utf-8") if record else None
    try:
        tree = load_tree(tree_path, registry=drone_registry(), services=services, tree_id=tree_id,
                         blackboard=blackboard)
        hooks = list(session.before_tick)
        if before_tick is not None:
            hooks.append(before_tick(session))
        ids = {k: o.node_id for k, o in tree.origins.items()}
        flight_record = FlightRecord(tree.root, stream=stream, keep=False, node_ids=ids)
        runner = Runner(tree.root, services=services, max_time=max_time, before_tick=hooks,
                        after_tick=session.after_tick, record=flight_record)
        result = runner.run()
    finally:
        if stream is not None:
            stream.close()
    t_end = settle(services.drone, result.t_end)
    outcome = "completed" if result.ok else "failed"
    summary = summarise(mission, outcome=outcome, reason=result.reason, t_end=t_end)
    if record is not None:
        write_record(record, mission, summary)
    session.close()
    return MissionRun(result, summary, session, tree)
