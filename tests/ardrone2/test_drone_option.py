"""``labdrone run --drone ardrone:HOST``: the host given on the command line is the one flown to
(over LABDRONE_ARDRONE_HOST), it is what the raw record keeps, and the emulator's truth is
looked for there."""

import json
import random

import pytest

from labdrone.drone.ardrone2 import ArDroneEmulator, EmulatorPorts
from labdrone.drone.ardrone2.truth_channel import TRUTH_PORT_OFFSET, truth_address_from_environment
from labdrone.executive.cli import main
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network

# TEST-NET-1 (RFC 5737): documentation addresses, nothing answers there. The environment points
# at it, so a run that reaches the emulator can only have used the host of --drone.
UNREACHABLE = "192.0.2.1"


def _emulator():
    """An emulator on loopback at a free port base (navdata base, video +1, AT +2)."""
    lab = load_lab(default_lab_path())
    rng = random.Random()
    for _ in range(20):
        base = rng.randrange(20000, 60000)
        emu = ArDroneEmulator(lab, ports=EmulatorPorts.from_base(base), seed=4)
        try:
            return emu.start(), base
        except OSError:
            emu.close()
    pytest.skip("no free block of loopback ports for the emulator")


def test_run_flies_the_emulator_at_the_host_given(monkeypatch, tmp_path, capsys):
    """``--drone ardrone:127.0.0.1`` with LABDRONE_ARDRONE_HOST elsewhere: the client configures
    the emulator and exchanges AT commands and navdata with it for the whole run; the raw
    record's manifest holds the host given."""
    emu, base = _emulator()
    monkeypatch.setenv("LABDRONE_ARDRONE_HOST", UNREACHABLE)
    monkeypatch.setenv("LABDRONE_ARDRONE_PORT_BASE", str(base))
    monkeypatch.setenv("LABDRONE_EMULATOR_TRUTH", "off")  # this in-process emulator serves no truth
    record = tmp_path / "flight"
    try:
        status = main(["run", "trees/demo.xml", "--drone", "ardrone:127.0.0.1", "--max-time", "2",
                       "--record", str(record)])
    finally:
        emu.close()
    out = capsys.readouterr().out
    assert status == 1 and "max_time: root RUNNING (failsafe landing)" in out  # stopped by --max-time
    assert "on the ardrone:127.0.0.1 drone" in out
    assert emu.config.get("general:navdata_demo") == "FALSE"  # the client's configuration arrived
    assert "custom:session_id" in emu.config
    # 2 s of AT packets every 30 ms is ~66; 20 leaves room for a loaded 2-core machine while still
    # needing the client to have talked to this emulator through the run, not once.
    assert emu.at_packets >= 20
    assert emu.triggers >= 1 and emu.navdata_sent >= 20
    manifest = json.loads((record / "drone_manifest.json").read_text())
    assert manifest["drone"]["link"]["host"] == "127.0.0.1"
    assert manifest["drone"]["link"]["navdata_port"] == base
    assert manifest["run"]["drone"] == "ardrone:127.0.0.1"


@pytest.mark.parametrize("env, host, expected", [
    ({"LABDRONE_ARDRONE_PORT_BASE": "15554"}, "127.0.0.1", ("127.0.0.1", 15554 + TRUTH_PORT_OFFSET)),
    ({"LABDRONE_ARDRONE_HOST": "127.0.0.1"}, "192.168.1.1", None),  # the host given wins: a real drone
    ({"LABDRONE_ARDRONE_HOST": "192.168.1.1"}, "localhost", ("localhost", 5554 + TRUTH_PORT_OFFSET)),
    ({"LABDRONE_EMULATOR_TRUTH": "off"}, "127.0.0.1", None),
])
def test_truth_is_looked_for_at_the_host_given(env, host, expected):
    """The emulator's truth channel is looked for on the drone's host as flown, not the variable's."""
    assert truth_address_from_environment(env, host=host) == expected
