"""MAVProxy (a real ground station, headless, in its own venv) detects the vehicle and prints the stages.

MAVProxy pulls opencv-python, which clashes with our opencv-python-headless, so it lives in its own
virtual environment (docs/mavlink.md). Looked up in $LABDRONE_MAVPROXY, /work/mavproxy-venv, PATH.
This is the one wall-clock test: MAVProxy runs in real time.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry import BridgeOptions, LandedState, MavlinkBridge, Stage, VehicleSnapshot, install_custom_mode_map

pytestmark = [pytest.mark.mavproxy, pytest.mark.network]


def find_mavproxy() -> str | None:
    """Path of ``mavproxy.py``: $LABDRONE_MAVPROXY (file or venv dir), /work/mavproxy-venv, PATH."""
    candidates = []
    env = os.environ.get("LABDRONE_MAVPROXY")
    if env:
        p = Path(env)
        candidates += [p, p / "bin" / "mavproxy.py"]
    candidates.append(Path("/work/mavproxy-venv/bin/mavproxy.py"))
    on_path = shutil.which("mavproxy.py")
    if on_path:
        candidates.append(Path(on_path))
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return str(c)
    return None


class MonotonicClock:
    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_mavproxy_detects_the_vehicle_and_prints_stage_statustexts(tmp_path):
    """MAVProxy prints "Detected vehicle 1:1", our stage names as modes, and "AP: Stage ..." texts."""
    exe = find_mavproxy()
    if exe is None:
        pytest.skip("MAVProxy not found ($LABDRONE_MAVPROXY, /work/mavproxy-venv, PATH); see docs/mavlink.md")
    home = tmp_path / "home"
    install_custom_mode_map(home / ".pymavlink")
    port = _free_udp_port()
    proc = subprocess.Popen(
        [exe, f"--master=udpin:127.0.0.1:{port}", "--daemon", "--non-interactive",
         f"--logfile={tmp_path / 'mavproxy.tlog'}", f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
        env={**os.environ, "HOME": str(home)}, cwd=tmp_path,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    clock = MonotonicClock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{port}"))
    stages = [Stage(0, "IDLE"), Stage(1, "INITIALISE"), Stage(2, "DETECT")]
    try:
        deadline = time.monotonic() + 40.0  # MAVProxy takes a few seconds to load its modules
        t_detected = None
        while time.monotonic() < deadline:
            text = "".join(lines)
            if t_detected is None and "Detected vehicle 1:1" in text:
                t_detected = clock.now()
            if "AP: Stage DETECT (2)" in text and ("DETECT>" in text or "Mode DETECT" in text):
                break
            # Once MAVProxy listens, step through the stages one second apart.
            stage = stages[0] if t_detected is None else stages[min(2, int(clock.now() - t_detected) + 1)]
            t = clock.now()
            bridge.publish(
                VehicleSnapshot(
                    t=t, estimate=StateEstimate(t, np.zeros(10), np.eye(10) * 0.01, "world"), stage=stage,
                    landed=LandedState.ON_GROUND if stage.id == 0 else LandedState.IN_AIR, armed=stage.id != 0,
                )
            )
            time.sleep(1 / 30)
    finally:
        bridge.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        reader.join(timeout=5)
    text = "".join(lines)
    assert "Detected vehicle 1:1" in text, text[-2000:]
    assert "AP: Stage INITIALISE (1)" in text and "AP: Stage DETECT (2)" in text, text[-2000:]
    # The custom mode map: MAVProxy names the stages (the prompt carries the mode) rather than
    # printing ArduCopter's STABILIZE/ACRO/ALT_HOLD for custom modes 0/1/2.
    assert "Mode IDLE" in text and ("DETECT>" in text or "Mode DETECT" in text), text[-2000:]
    assert "STABILIZE" not in text and "ALT_HOLD" not in text
    assert "fence breach" not in text


@pytest.mark.parametrize("mavproxy_signs", [True, False])
def test_mavproxy_and_a_signing_vehicle(tmp_path, mavproxy_signs):
    """Signing key on: MAVProxy with ``signing setup <pass>`` is heard; one without is refused,
    and in both cases it still receives the (signed) telemetry and detects the vehicle."""
    exe = find_mavproxy()
    if exe is None:
        pytest.skip("MAVProxy not found ($LABDRONE_MAVPROXY, /work/mavproxy-venv, PATH); see docs/mavlink.md")
    passphrase = "labdrone-lab-key"  # one word: MAVProxy takes the first argument
    home = tmp_path / "home"
    install_custom_mode_map(home / ".pymavlink")
    port = _free_udp_port()
    argv = [exe, f"--master=udpin:127.0.0.1:{port}", "--daemon", "--non-interactive", f"--state-basedir={tmp_path}"]
    if mavproxy_signs:
        argv.append(f"--cmd=signing setup {passphrase}")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            text=True, env={**os.environ, "HOME": str(home)}, cwd=tmp_path)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    clock = MonotonicClock()
    key = hashlib.sha256(passphrase.encode()).digest()  # MAVProxy's key derivation
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{port}", signing_key=key))
    try:
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline:
            st = bridge.stats()
            heard = st.rx_packets > 0 or st.rx_unsigned_refused > 0
            if "Detected vehicle 1:1" in "".join(lines) and heard and st.rx_packets + st.rx_unsigned_refused >= 3:
                break
            t = clock.now()
            bridge.publish(VehicleSnapshot(t=t, estimate=StateEstimate(t, np.zeros(10), np.eye(10) * 0.01, "world"),
                                           stage=Stage(0, "IDLE")))
            bridge.poll_commands()
            time.sleep(1 / 30)
        st = bridge.stats()
    finally:
        bridge.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        reader.join(timeout=5)
    assert "Detected vehicle 1:1" in "".join(lines)  # our signed frames reach it either way
    if mavproxy_signs:
        assert st.rx_packets >= 3 and st.rx_unsigned_refused == 0
    else:
        assert st.rx_packets == 0 and st.rx_unsigned_refused >= 3


def test_a_command_typed_in_mavproxy_reaches_the_mission_and_is_acknowledged(tmp_path):
    """``long MISSION_START 1`` at MAVProxy's prompt: poll_commands yields it; MAVProxy prints
    IN_PROGRESS, then ACCEPTED once the snapshot shows the tree took off for instrument 1."""
    exe = find_mavproxy()
    if exe is None:
        pytest.skip("MAVProxy not found ($LABDRONE_MAVPROXY, /work/mavproxy-venv, PATH); see docs/mavlink.md")
    home = tmp_path / "home"
    install_custom_mode_map(home / ".pymavlink")
    port = _free_udp_port()
    # Interactive (no --daemon): MAVProxy reads its commands from our pipe.
    proc = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={tmp_path}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.PIPE, text=True,
                            env={**os.environ, "HOME": str(home)}, cwd=tmp_path)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    clock = MonotonicClock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{port}"))
    stage, landed, instrument = Stage(0, "IDLE"), LandedState.ON_GROUND, -1
    received = []
    detected_at, typed = None, False
    try:
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline and "MISSION_START: ACCEPTED" not in "".join(lines):
            t = clock.now()
            bridge.publish(VehicleSnapshot(t=t, estimate=StateEstimate(t, np.zeros(10), np.eye(10) * 0.01, "world"),
                                           stage=stage, landed=landed, instrument=instrument))
            for command in bridge.poll_commands():  # the executive's side: into the blackboard...
                received.append(command)
                # ...and the tree acts on it a few ticks later.
                stage, landed, instrument = Stage(1, "INITIALISE"), LandedState.TAKEOFF, command.params["instrument"]
            if detected_at is None and "Detected vehicle 1:1" in "".join(lines):
                detected_at = t
            if not typed and detected_at is not None and t - detected_at > 0.5:  # MAVProxy knows our address
                proc.stdin.write("long MISSION_START 1\n")
                proc.stdin.flush()
                typed = True
            time.sleep(1 / 30)
    finally:
        bridge.close()
        proc.kill()  # interactive MAVProxy ignores SIGTERM
        proc.wait(timeout=10)
        reader.join(timeout=5)
    text = "".join(lines)
    assert [(c.kind.value, dict(c.params)) for c in received] == [("mission_start", {"instrument": 1})], text[-2000:]
    assert "Got COMMAND_ACK: MISSION_START: IN_PROGRESS" in text, text[-2000:]
    assert "Got COMMAND_ACK: MISSION_START: ACCEPTED" in text, text[-2000:]
    assert text.index("MISSION_START: IN_PROGRESS") < text.index("AP: Stage INITIALISE (1)") < text.index(
        "MISSION_START: ACCEPTED")
