"""Ground commands reach the mission through the root blackboard only (issue 6's rule): the
pipeline writes ``ground_<kind>`` and, for MISSION_START / USER_1, the instrument to inspect."""

from __future__ import annotations

from types import MappingProxyType

from labdrone.behaviours import NavdataCache
from labdrone.bt import Blackboard
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock
from labdrone.executive.mission import MissionContext, MissionOptions
from labdrone.lab import default_lab_path, load_lab
from labdrone.telemetry import CommandKind, GroundCommand


class _Bridge:
    """The two bridge calls the pipeline makes, with queued commands (no sockets)."""

    def __init__(self, commands):
        self.commands = list(commands)

    def poll_commands(self):
        out, self.commands = self.commands, []
        return out

    def publish(self, snapshot):
        self.snapshot = snapshot


def test_mission_start_sets_the_instrument_and_is_recorded():
    """MISSION_START with instrument 1 -> blackboard ground_mission_start (its time) and
    instrument = the lab's second instrument; telemetry then reports that index."""
    lab = load_lab(default_lab_path())
    clock = SimClock()
    cmd = GroundCommand(CommandKind.MISSION_START, MappingProxyType({"instrument": 1}), t=0.5, id=1)
    bridge = _Bridge([cmd])
    ctx = MissionContext(lab=lab, drone=StubDrone(), clock=clock, navdata=NavdataCache(),
                         options=MissionOptions(instrument=lab.instruments[0].name, inspect_s=5.0), bridge=bridge)
    bb = Blackboard()
    ctx.blackboard = bb
    ctx.before_tick(0.0)
    ctx.after_tick(0.0)
    assert bb.get("ground_mission_start") == 0.5
    assert bb.get("instrument") == lab.instruments[1].name
    assert bridge.snapshot.instrument == 1
    assert ("ground_command", {"command": "mission_start", "params": {"instrument": 1}}) == ctx.log.events[0][1:]
