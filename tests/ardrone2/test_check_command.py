"""``labdrone check`` against the emulator on loopback: every check passes on a healthy drone, a
1.x firmware and a flat battery fail with what to do, an unreachable drone stops at the first."""

import argparse
import random
import socket
from dataclasses import replace

import pytest

from labdrone.drone.ardrone2 import ArDroneEmulator, EmulatorPorts
from labdrone.executive import check_command
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network


def _lab(battery=1.0):
    base = load_lab(default_lab_path())
    sim = replace(base.sim, navdata=replace(base.sim.navdata, loss=0.0, jitter_s=0.0),
                  video=replace(base.sim.video, drop_probability=0.0, corrupt_probability=0.0),
                  battery=replace(base.sim.battery, initial_fraction=battery))
    return replace(base, sim=sim)


def _emulator(lab, **options):
    """An emulator at the drone's port layout shifted to a free base (FTP at base - 3)."""
    rng = random.Random()
    for _ in range(20):
        base = rng.randrange(20000, 60000)
        emu = ArDroneEmulator(lab, ports=EmulatorPorts.from_base(base), seed=3, **options)
        try:
            emu.start()
        except OSError:
            emu.close()
            continue
        if emu.ports.ftp == base - 3:
            return emu, base
        emu.close()
    pytest.skip("no free block of loopback ports for the emulator")


def check(argv, capsys):
    parser = argparse.ArgumentParser()
    check_command.add_arguments(parser)
    code = check_command.run(parser.parse_args(argv))
    return code, capsys.readouterr().out


def test_every_check_passes_on_the_emulator(capsys):
    """Reachable, firmware 2.4.8 over FTP, navdata and its rate, config ACKs, state, battery,
    video: eight PASS lines and exit status 0."""
    emu, base = _emulator(_lab())
    try:
        code, out = check(["--drone", "ardrone:127.0.0.1", "--port-base", str(base)], capsys)
    finally:
        emu.close()
    assert code == 0, out
    passes = [line.split(":")[0] for line in out.splitlines() if line.startswith("PASS")]
    assert passes == ["PASS reachable", "PASS firmware", "PASS navdata", "PASS navdata rate", "PASS config",
                      "PASS state", "PASS battery", "PASS video"]
    assert "2.4.8 (ftp://127.0.0.1:" in out and "all 8 checks passed" in out


def test_old_firmware_and_flat_battery_fail_with_a_remedy(capsys):
    """version.txt 1.11.5 and a 15 % battery: two FAIL lines, each followed by what to do; exit 1."""
    emu, base = _emulator(_lab(battery=0.15), firmware_version="1.11.5")
    try:
        code, out = check(["--drone", "ardrone:127.0.0.1", "--port-base", str(base), "--min-battery", "0.3"], capsys)
    finally:
        emu.close()
    assert code == 1
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert [f.split(":")[0] for f in fails] == ["FAIL firmware", "FAIL battery"]
    assert "'1.11.5'" in out and "15 % (at least 30 % needed)" in out and "-> charge or swap the battery" in out
    assert "2 of 8 checks failed (firmware, battery)" in out


def test_unreachable_drone_stops_at_the_first_check(capsys):
    """Nothing listening: FAIL reachable with the Wi-Fi advice, nothing else tried, exit 1; a bad
    --drone value is an option error (exit 2)."""
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    base = probe.getsockname()[1] - 1  # the video port (base + 1) is bound but not listening
    try:
        code, out = check(["--drone", "ardrone:127.0.0.1", "--port-base", str(base), "--timeout", "1"], capsys)
    finally:
        probe.close()
    assert code == 1 and out.count("FAIL") == 1 and "FAIL reachable" in out and "Wi-Fi" in out
    with pytest.raises(SystemExit) as exc:
        check(["--drone", "bebop:1.2.3.4"], capsys)
    assert exc.value.code == 2 and "expected ardrone or ardrone:HOST" in capsys.readouterr().err
