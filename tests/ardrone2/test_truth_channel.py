"""The emulator's ground-truth side channel: round trip, clock offset, where to look for it, refusals."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from labdrone.drone.ardrone2 import ArDroneEmulator, EmulatorPorts
from labdrone.drone.ardrone2.truth_channel import (TRUTH_PORT_OFFSET, TruthServer, fetch_truth,
                                                   truth_address_from_environment)
from labdrone.drone.types import ControlState
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network


class _ShiftedClock:
    """The emulator's clock: ``time.monotonic`` minus a known offset (s)."""

    def __init__(self, offset_s: float) -> None:
        self.offset_s = offset_s

    def now(self) -> float:
        return time.monotonic() - self.offset_s


def test_round_trip_and_clock_offset():
    """The arrays come back bit for bit; times are shifted onto the reader's clock by the measured
    offset (the emulator's clock runs 1000.25 s behind; loopback round trips < 50 ms)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.0, 0.005)
    states = rng.normal(size=(len(t), 10))
    codes = np.full(len(t), int(ControlState.HOVERING), dtype=np.int8)
    codes[-1] = int(ControlState.LANDED)
    clock = _ShiftedClock(1000.25)
    server = TruthServer(lambda: (clock.now(), t, states, codes), clock.now).start()
    try:
        truth = fetch_truth(("127.0.0.1", server.port), now=time.monotonic)
    finally:
        server.close()
    assert truth.clock_offset_s == pytest.approx(1000.25, abs=max(truth.offset_uncertainty_s, 1e-4) + 1e-3)
    assert truth.offset_uncertainty_s < 0.05
    np.testing.assert_array_equal(truth.states, states)
    np.testing.assert_allclose(truth.t, t + truth.clock_offset_s, rtol=0, atol=1e-9)
    assert len(truth) == len(t) and truth.control_states[-1] == ControlState.LANDED
    arrays = truth.as_arrays()
    assert set(arrays) >= {"t", "state", "control_state"} and arrays["state"].shape == (len(t), 10)


def test_nothing_listening_is_an_oserror():
    """A real drone (or no emulator) has no truth port: OSError, which the run takes as "no truth"."""
    server = TruthServer(lambda: (0.0, np.zeros(0), np.zeros((0, 10)), np.zeros(0, np.int8)), lambda: 0.0).start()
    port = server.port
    server.close()
    with pytest.raises(OSError):
        fetch_truth(("127.0.0.1", port), now=time.monotonic, timeout_s=0.5)


@pytest.mark.parametrize("env, expected", [
    ({}, None),  # the real drone's 192.168.1.1 by default: never looked for
    ({"LABDRONE_ARDRONE_HOST": "192.168.1.1"}, None),
    ({"LABDRONE_ARDRONE_HOST": "127.0.0.1", "LABDRONE_ARDRONE_PORT_BASE": "15554"}, ("127.0.0.1", 15554 + TRUTH_PORT_OFFSET)),
    ({"LABDRONE_ARDRONE_HOST": "localhost"}, ("localhost", 5554 + TRUTH_PORT_OFFSET)),
    ({"LABDRONE_ARDRONE_HOST": "127.0.0.1", "LABDRONE_EMULATOR_TRUTH": "off"}, None),
    ({"LABDRONE_EMULATOR_TRUTH": "10.0.0.5:17000"}, ("10.0.0.5", 17000)),
])
def test_where_the_truth_is_looked_for(env, expected):
    """Only on a loopback drone address (or where LABDRONE_EMULATOR_TRUTH says), at navdata port + 4."""
    assert truth_address_from_environment(env) == expected


def test_malformed_truth_address_names_the_variable():
    with pytest.raises(ValueError, match="LABDRONE_EMULATOR_TRUTH"):
        truth_address_from_environment({"LABDRONE_EMULATOR_TRUTH": "nowhere"})


def test_emulator_serves_its_simulator_truth():
    """`ArDroneEmulator.truth_arrays` behind a `TruthServer`: the simulator's states, 5 ms apart,
    on the reader's clock, the drone on the ground (it was not flown)."""
    lab = load_lab(default_lab_path())
    lab = replace(lab, sim=replace(lab.sim, wind=replace(lab.sim.wind, gust_std_m_s=0.0)))
    with ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=2) as emu:
        server = TruthServer(emu.truth_arrays, emu.now).start()
        try:
            time.sleep(0.3)
            truth = fetch_truth(("127.0.0.1", server.port), now=time.monotonic)
        finally:
            server.close()
    assert len(truth) >= 10 and truth.states.shape == (len(truth), 10)
    assert np.median(np.diff(truth.t)) == pytest.approx(0.005, abs=1e-6)
    assert truth.t[-1] == pytest.approx(time.monotonic(), abs=2.0)
    assert truth.control_states[-1] == ControlState.LANDED
    assert abs(truth.states[-1, 2]) < 0.05  # on the floor
