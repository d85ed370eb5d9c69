"""The dead-reckoning clock of the map-less mode, on a stubbed drone (no world source, no frames).

`MissionContext.dead_reckoning_s` counts the time the filter has flown on navdata alone: held at
0 while the drone stands on the pad before its first fix (its start pose is the lab's home),
growing from lift-off; the control hook flies the autopilot while it is within
``[mission] max_dead_reckoning_s`` and sends the hover command past it. No pose source exists
here, so the clock never restarts.
"""

from __future__ import annotations

import dataclasses

from py_trees.common import Status

from labdrone.autopilot import Setpoint
from labdrone.behaviours import DeadReckoningBounded, HasMapSource, NavdataCache
from labdrone.bt import Blackboard, Literal, PortValues, check_port_value
from labdrone.drone.stub import StubDrone
from labdrone.drone.types import ControlState, StateBit
from labdrone.executive.clock import SimClock
from labdrone.executive.mission import MissionContext, MissionOptions
from labdrone.lab import default_lab_path, load_lab

TICK = 1.0 / 30.0


def _ports(cls):
    specs = {p.name: p for p in cls.PORTS}
    bindings = {p.name: Literal(check_port_value(p, p.default)) for p in cls.PORTS if p.has_default}
    return PortValues(specs, bindings, Blackboard())


def _with_flow(state, sample):
    """The stub's navdata with the VISION bit (optical flow valid): its velocities are used."""
    return dataclasses.replace(sample, state=sample.state | StateBit.VISION)


def _fly(until: float, takeoff_at: float):
    lab = load_lab(default_lab_path())
    clock, drone, navdata = SimClock(), StubDrone(takeoff_duration=1.0, navdata_script=_with_flow), NavdataCache()
    ctx = MissionContext(lab=lab, drone=drone, clock=clock, navdata=navdata,
                         options=MissionOptions(instrument=lab.instruments[0].name, inspect_s=5.0))
    ctx.blackboard = Blackboard()
    seen = []
    t, k = 0.0, 0
    while t < until:
        k += 1
        t = k * TICK
        clock.advance_to(t)
        drone.step_to(t)
        navdata.drain(drone, t)
        if abs(t - takeoff_at) < TICK / 2:
            drone.takeoff()
        ctx.before_tick(t)
        if navdata.latest is not None and navdata.latest.control_state in (ControlState.HOVERING, ControlState.FLYING):
            if ctx.autopilot.target is None:
                ctx.set_target(Setpoint(1.0, 0.0, 1.0, 0.0))
        ctx.after_tick(t)
        seen.append((t, ctx.dead_reckoning_s(t), navdata.latest.control_state if navdata.latest else None))
    return ctx, drone, seen


def test_clock_held_on_the_pad_then_counts_from_lift_off():
    """0 on the ground before the first fix; afterwards it grows one for one with the clock from
    the last grounded tick (within a navdata period, 1/15 s, plus a tick)."""
    ctx, _, seen = _fly(6.0, takeoff_at=1.0)
    assert not ctx.has_map_source  # a StubDrone has no poll_visual_poses
    grounded = [(t, dr) for t, dr, cs in seen if cs is not None and not cs.airborne]
    assert grounded and all(dr == 0.0 for _, dr in grounded)
    t_last_ground = grounded[-1][0]
    t, dr, _ = seen[-1]
    assert abs(dr - (t - t_last_ground)) < 1.0 / 15.0 + TICK


def test_autopilot_flies_within_the_bound_and_hovers_past_it():
    """With max_dead_reckoning_s = 30 the autopilot's command goes out (not hover) just after
    lift-off; the DeadReckoningBounded guard holds; with the bound lowered below the time flown
    the guard fails and the same tick's command is the hover."""
    ctx, drone, seen = _fly(5.0, takeoff_at=1.0)
    sends = [e for e in drone.events if e.kind == "send"]
    assert sends and not sends[-1].command.hover
    guard = DeadReckoningBounded("guard", ports=_ports(DeadReckoningBounded), mission=ctx)
    assert guard.update() == Status.SUCCESS
    has_map = HasMapSource("map", ports=_ports(HasMapSource), mission=ctx)
    assert has_map.update() == Status.FAILURE
    ctx.max_dead_reckoning_s = 0.2  # now past the bound: the guard fails, the hook hovers
    assert guard.update() == Status.FAILURE
    ctx.after_tick(ctx.now())
    assert drone.events[-1].kind == "send" and drone.events[-1].command.hover
