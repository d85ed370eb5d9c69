"""The runner: fixed-rate ticks on the clock, hooks, stop conditions, failsafe landing, record."""

import os
import signal

import pytest
from py_trees.common import Status

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices
from labdrone.drone.stub import StubDrone, StubEvent
from labdrone.drone.types import ControlState
from labdrone.executive.clock import SimClock, WallClock
from labdrone.executive.record import FlightRecord
from labdrone.executive.run_command import _run_with_signals
from labdrone.executive.runner import Runner


def test_ticks_at_fixed_rate_with_hooks_and_stepped_drone(build, services):
    """Ticks fall at k/rate_hz; hooks see that time; the stub is stepped to it before the tick."""
    tree = build('<Sleep msec="1000"/>')
    seen_before, seen_after, drone_times = [], [], []
    hook = lambda t: (seen_before.append(t), drone_times.append(services.drone.now))  # noqa: E731
    result = Runner(tree.root, services=services, rate_hz=10, before_tick=[hook],
                    after_tick=[seen_after.append]).run()
    assert result.reason == "success" and result.ticks == 11
    assert seen_before == pytest.approx([k / 10 for k in range(11)], abs=1e-12)
    assert seen_after == seen_before and drone_times == seen_before


def test_max_time_halts_tree_and_lands(build, services):
    """At max_time the running tree is halted (terminate runs) and the drone told to land."""
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>')
    record = FlightRecord(tree.root)
    result = Runner(tree.root, services=services, max_time=4.0, record=record).run()
    assert result.reason == "max_time" and result.landed_by_failsafe
    assert tree.root.status == Status.INVALID
    assert result.t_end == pytest.approx(4.0, abs=1 / 30 + 1e-9)
    assert [e.kind for e in services.drone.events if e.kind in ("takeoff", "land")] == ["takeoff", "land"]
    events = [x["event"] for x in record.lines if "event" in x]
    assert events[-3:] == ["failsafe", "landed", "stop"] and record.lines[-1]["reason"] == "max_time"
    assert result.land_confirmed is True
    # the stub lands in 1.5 s: confirmed by the first 15 Hz sample in LANDED, on the tick grid
    assert result.t_shutdown - result.t_end == pytest.approx(1.5, abs=1 / 15 + 1 / 30 + 1e-9)


def test_request_stop_and_hook_exception_end_in_landing(build, services):
    """A stop request (signal) or an exception in a hook ends the run with the failsafe landing."""
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>')
    runner = Runner(tree.root, services=services)
    runner.before_tick.append(lambda t: runner.request_stop("SIGINT") if t >= 3.0 else None)
    result = runner.run()
    assert result.reason == "stopped: SIGINT" and result.landed_by_failsafe
    fresh = MissionServices(drone=StubDrone(), clock=SimClock(), navdata=NavdataCache())
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>', services_=fresh)

    def boom(t):
        if t >= 3.0:
            raise RuntimeError("estimator diverged")
    result = Runner(tree.root, services=fresh, before_tick=[boom]).run()
    assert result.reason == "exception: RuntimeError: estimator diverged" and result.landed_by_failsafe
    assert result.t_end == pytest.approx(3.0, abs=1 / 30 + 1e-9) and fresh.drone.calls("land")


def test_landed_drone_is_not_told_to_land_again(build, services):
    """When navdata shows the drone landed at the end, the shutdown sends no extra land."""
    tree = build('<Sequence><TakeOff/><Land/></Sequence>')
    result = Runner(tree.root, services=services).run()
    assert result.reason == "success" and not result.landed_by_failsafe
    assert len(services.drone.calls("land")) == 1


def test_record_lists_each_change_once(build, services):
    """The record has one line per status change with paths unique among same-named siblings."""
    tree = build('<Sequence><Sleep msec="100"/><Sleep msec="100"/></Sequence>')
    record = FlightRecord(tree.root)
    Runner(tree.root, services=services, rate_hz=20, record=record).run()
    changes = [(x["path"], x["old"], x["new"]) for x in record.lines if "path" in x]
    assert ("/Sequence/Sleep[0]", "INVALID", "RUNNING") in changes
    assert ("/Sequence/Sleep[1]", "RUNNING", "SUCCESS") in changes
    assert len(changes) == len(set(changes)) == record.changes


def test_runner_rejects_bad_options(build, services):
    """Rate and max_time are validated with messages naming them."""
    tree = build("<AlwaysSuccess/>")
    with pytest.raises(ValueError, match="rate_hz"):
        Runner(tree.root, services=services, rate_hz=0)
    with pytest.raises(ValueError, match="max_time"):
        Runner(tree.root, services=services, max_time=-1)


def test_sigint_during_run_halts_and_lands(build, services):
    """A real SIGINT delivered mid-flight stops the CLI's runner, halts the tree and lands."""
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>')
    runner = Runner(tree.root, services=services)
    runner.before_tick.append(lambda t: os.kill(os.getpid(), signal.SIGINT) if abs(t - 3.0) < 1e-6 else None)
    previous = signal.getsignal(signal.SIGINT)
    result = _run_with_signals(runner)
    assert result.reason == "stopped: SIGINT" and result.landed_by_failsafe
    assert result.t_end == pytest.approx(3.0, abs=1 / 30 + 1e-9)
    assert tree.root.status == Status.INVALID
    assert signal.getsignal(signal.SIGINT) is previous  # the handler is restored


class FakeWall:
    """A monotonic source and sleep for WallClock: every ``late_every``-th sleep oversleeps by ``lateness`` s."""

    def __init__(self, *, late_every: int, lateness: float):
        self.t = 100.0
        self.sleeps = 0
        self.late_every = late_every
        self.lateness = lateness

    def source(self):
        return self.t

    def sleep(self, dt):
        self.sleeps += 1
        self.t += dt + (self.lateness if self.sleeps % self.late_every == 0 else 0.0)


def test_wall_clock_runner_skips_missed_slots(build):
    """On the wall clock a tick more than one period late skips the missed slots instead of bursting."""
    fake = FakeWall(late_every=10, lateness=0.25)
    clock = WallClock(source=fake.source, sleep=fake.sleep)
    assert clock.now() == 0.0
    services = MissionServices(clock=clock, navdata=NavdataCache())
    tree = build('<Sleep msec="2000"/>', services_=services)
    times = []
    result = Runner(tree.root, services=services, rate_hz=10, after_tick=[times.append]).run()
    assert result.reason == "success" and result.overruns >= 1
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert all(g == pytest.approx(0.1) or g > 0.2 for g in gaps)  # on the 0.1 s grid, or a skip
    assert all(abs(t / 0.1 - round(t / 0.1)) < 1e-6 for t in times)  # every tick on a slot
    assert result.ticks == len(times) < 21  # slots skipped, not burst through


def test_failing_land_call_is_reported_not_raised(build, services):
    """If the failsafe's land() itself raises (link down), the run still ends with a result saying so."""
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>')
    drone = services.drone

    def broken_land():
        raise ConnectionError("link down")
    drone.land = broken_land
    result = Runner(tree.root, services=services, max_time=4.0).run()
    assert not result.landed_by_failsafe
    assert result.reason == "max_time; failsafe land() failed: ConnectionError: link down"


class FullDisk:
    """A stream whose writes fail like a full disk after ``ok`` lines."""

    def __init__(self, ok: int):
        self.ok = ok
        self.lines = 0

    def write(self, text):
        self.lines += 1
        if self.lines > self.ok:
            raise OSError(28, "No space left on device")

    def flush(self):
        pass


def test_record_io_errors_do_not_stop_the_flight(build, services):
    """A flight record that cannot be written (disk full, closed pipe) is dropped; the mission goes on."""
    tree = build('<Sequence><TakeOff/><Hover duration="1"/><Land/></Sequence>')
    echoed = []

    def closed_pipe(text):
        echoed.append(text)
        if len(echoed) > 3:
            raise BrokenPipeError(32, "Broken pipe")
    record = FlightRecord(tree.root, stream=FullDisk(ok=5), echo=closed_pipe)
    result = Runner(tree.root, services=services, record=record).run()
    assert result.reason == "success"
    assert len(record.sink_errors) == 2 and any("No space left" in e for e in record.sink_errors)
    assert record.stream is None and record.echo is None and len(echoed) == 4
    assert record.lines[-1]["event"] == "stop"  # the in-memory record is complete


class DeafToLand(StubDrone):
    """A stub that loses its first ``lost`` land requests (AT commands are unacknowledged UDP)."""

    def __init__(self, *, lost: int, **kw):
        super().__init__(**kw)
        self.lost = lost

    def land(self):
        if self.lost > 0:
            self.lost -= 1
            self.events.append(StubEvent(self.now, "land_lost"))
            return
        super().land()


def test_failsafe_landing_resends_a_lost_land_until_navdata_says_landed(build):
    """The first land request is lost: the shutdown keeps draining navdata and re-sends land every
    0.5 s until LANDED is seen; only then does run() return (and the caller close the link)."""
    drone = DeafToLand(lost=1)
    services = MissionServices(drone=drone, clock=SimClock(), navdata=NavdataCache())
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>', services_=services)
    result = Runner(tree.root, services=services, max_time=4.0).run()
    assert result.landed_by_failsafe and result.land_confirmed is True
    lands = drone.calls("land")
    assert len(lands) == 1 and lands[0].t - result.t_end == pytest.approx(0.5, abs=1 / 30 + 1e-9)
    assert services.navdata.latest.control_state == ControlState.LANDED and not drone.closed
    assert result.t_shutdown == pytest.approx(lands[0].t + 1.5, abs=1 / 15 + 1 / 30 + 1e-9)
    assert not drone.calls("emergency")


def test_failsafe_landing_cuts_the_motors_when_landed_is_never_seen(build, caplog):
    """Every land request lost: after land_timeout the runner cuts the motors with a loud warning
    and says so in the result."""
    drone = DeafToLand(lost=10**6)
    services = MissionServices(drone=drone, clock=SimClock(), navdata=NavdataCache())
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>', services_=services)
    with caplog.at_level("WARNING", logger="labdrone.executive"):
        result = Runner(tree.root, services=services, max_time=4.0, land_timeout=3.0).run()
    assert result.land_confirmed is False and "EMERGENCY MOTOR CUT" in result.reason
    assert drone.calls("emergency") and drone.calls("emergency")[0].t - result.t_end == pytest.approx(3.0, abs=0.04)
    assert len(drone.calls("land_lost")) == 1 + 5  # the first request, then one every 0.5 s before 3 s
    assert any("EMERGENCY MOTOR CUT" in r.getMessage() for r in caplog.records)


def test_failsafe_landing_confirms_on_the_wall_clock(build):
    """On a WallClock (fake sleep) the confirmation loop sleeps on the tick grid until LANDED."""
    fake = FakeWall(late_every=10**9, lateness=0.0)
    clock = WallClock(source=fake.source, sleep=fake.sleep)
    drone = DeafToLand(lost=1)
    services = MissionServices(drone=drone, clock=clock, navdata=NavdataCache())
    tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>', services_=services)

    result = Runner(tree.root, services=services, max_time=4.0).run()
    assert result.land_confirmed is True and drone.calls("land")
    assert result.reason == "max_time" and fake.sleeps > (4.0 + 0.5 + 1.5) * 30 - 3  # ticks, resend, landing
