"""The client against the emulator on loopback: bootstrap, configuration, navdata, flight signs,
video, damaged traffic, the com watchdog. Every test starts and stops its own emulator."""

import math
import socket
import struct
import time
from dataclasses import replace

import numpy as np
import pytest

from labdrone.drone.ardrone2 import ArDroneClient, ArDroneEmulator, ArDroneLink, EmulatorPorts
from labdrone.drone.ardrone2 import at, navdata, video
from labdrone.drone.interface import Drone
from labdrone.drone.types import CameraId, Command, ControlState, StateBit
from labdrone.executive.clock import WallClock
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network


@pytest.fixture(scope="module")
def lab():
    """The default lab with a loss-free, jitter-free Wi-Fi link (so counts are exact), no gusts,
    and a brisker take-off and landing (the tests wait for them in wall-clock time)."""
    base = load_lab(default_lab_path())
    sim = base.sim
    sim = replace(sim, navdata=replace(sim.navdata, loss=0.0, jitter_s=0.0),
                  video=replace(sim.video, drop_probability=0.0, corrupt_probability=0.0, jitter_s=0.0),
                  command=replace(sim.command, loss=0.0, jitter_s=0.0),
                  wind=replace(sim.wind, gust_std_m_s=0.0),
                  dynamics=replace(sim.dynamics, takeoff_climb_m_s=1.2, landing_descent_m_s=0.8))
    return replace(base, sim=sim)


@pytest.fixture
def pair(lab):
    emu = ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=11).start()
    p = emu.ports
    client = ArDroneClient(clock=WallClock(), lab=lab, session_id=0x5EED,
                           link=ArDroneLink(host="127.0.0.1", at_port=p.at, navdata_port=p.navdata, video_port=p.video,
                                            navdata_demo=True))  # the ~15 Hz demo mode these tests count
    try:
        yield emu, client
    finally:
        client.close()
        emu.close()


def wait_for(predicate, timeout_s, what):
    """Poll ``predicate`` every 20 ms until true; fail naming ``what`` after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}")


def collect(client, duration_s):
    samples = []
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        samples += client.poll_navdata()
        time.sleep(0.02)
    return samples + client.poll_navdata()


def fly(client, command, duration_s):
    client.send(command)
    samples = collect(client, duration_s)
    client.send(Command.hover_command())
    return samples


def test_bootstrap_configuration_rate_and_si_conversion(pair, lab):
    """Bootstrap -> every config ACKed in order; demo navdata ~15 Hz; each sample is the emulator's
    sample converted back exactly (to float32/1 mm); t_capture = arrival - the lab's navdata delay."""
    emu, client = pair
    assert isinstance(client, Drone)
    wait_for(lambda: client.configs_pending == 0, 8.0, "the configuration to be acknowledged")
    st = client.stats()
    assert st.configs_failed == 0 and st.configs_acked >= 8 and st.navdata_bootstrap >= 1
    assert emu.config["custom:session_id"] == "00005eed"
    assert emu.config["general:navdata_demo"] == "TRUE"
    assert float(emu.config["control:euler_angle_max"]) == lab.firmware.euler_angle_max
    assert float(emu.config["control:control_vz_max"]) == pytest.approx(lab.firmware.control_vz_max * 1000.0)
    assert emu.configs_refused == 0
    client.poll_navdata()
    samples = collect(client, 1.5)
    assert 18 <= len(samples) <= 26  # 15 Hz x 1.5 s = 22.5; a loaded 2-core runner bunches a few
    assert all(s.state & StateBit.NAVDATA_DEMO for s in samples)
    assert all(b.seq > a.seq for a, b in zip(samples, samples[1:]))
    sent = dict(emu.recorded_samples())
    for s in samples:
        truth = sent[s.seq]
        assert s.t_received - s.t_capture == pytest.approx(lab.sim.navdata.delay_s, abs=1e-9)
        assert s.control_state == truth.control_state == ControlState.LANDED
        for name in ("roll", "pitch", "vx", "vy", "vz"):
            assert getattr(s, name) == pytest.approx(getattr(truth, name), abs=1e-6)  # float32 mdeg, mm/s
        assert math.remainder(s.yaw - truth.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
        assert s.altitude == pytest.approx(truth.altitude, abs=0.0005)  # integer mm
        assert s.battery == pytest.approx(truth.battery, abs=0.005)  # integer percent


def test_flight_signs_take_off_move_and_land(pair):
    """Take-off; +pitch moves +x (nose down), +roll moves -y, +yaw turns left, +gaz climbs, each
    seen the same way in the truth and in the converted navdata; land."""
    emu, client = pair
    client.takeoff()
    wait_for(lambda: any(s.control_state == ControlState.HOVERING for s in client.poll_navdata()), 8.0, "hovering")
    assert emu.snapshot().position[2] > 0.7

    a = emu.snapshot()
    nav = fly(client, Command(pitch=0.4), 1.0)
    b = emu.snapshot()
    assert b.position[0] - a.position[0] > 0.1
    assert np.mean([s.pitch for s in nav[3:]]) > 0.03  # nose down, rad (0.4 x 0.21 = 0.084 commanded)
    assert nav[-1].vx > 0.2

    collect(client, 0.4)  # let the hover hold brake a little
    a = emu.snapshot()
    nav = fly(client, Command(roll=0.4), 1.0)
    b = emu.snapshot()
    assert b.position[1] - a.position[1] < -0.1
    assert np.mean([s.roll for s in nav[3:]]) > 0.03  # right side down
    assert nav[-1].vy < -0.2

    a = emu.snapshot()
    nav = fly(client, Command(yaw=0.5), 0.8)
    b = emu.snapshot()
    turned = math.remainder(b.yaw - a.yaw, 2 * math.pi)
    assert turned > 0.3  # 0.5 x 1.75 rad/s x 0.8 s = 0.7 rad less the lags
    nav_turn = math.remainder(nav[-1].yaw - nav[0].yaw, 2 * math.pi)
    assert nav_turn > 0.3

    a = emu.snapshot()
    nav = fly(client, Command(gaz=0.6), 0.8)
    b = emu.snapshot()
    assert b.position[2] - a.position[2] > 0.1
    assert nav[-1].altitude - nav[0].altitude > 0.1

    client.land()
    wait_for(lambda: any(s.control_state == ControlState.LANDED for s in client.poll_navdata()), 8.0, "landed")
    assert emu.snapshot().position[2] < 0.05
    assert client.stats().navdata_malformed == 0


def test_video_frames_decode_and_camera_switch(pair, lab):
    """Frames decode to the emulator's images (PaVE frame number = Frame.seq); t_capture = arrival -
    the video delay; select_camera(BOTTOM) brings 320x240 bottom frames."""
    emu, client = pair
    frame = wait_for(client.latest_frame, 8.0, "a video frame")
    assert frame.camera == CameraId.FRONT and frame.image.shape == (360, 640)
    assert frame.t_received - frame.t_capture == pytest.approx(lab.sim.video.delay_s, abs=1e-9)
    frame = wait_for(client.latest_frame, 2.0, "another frame")
    source = emu.recorded_image(frame.seq)
    assert source is not None
    assert np.abs(frame.image.astype(int) - source).mean() < 5.0  # H.264 ultrafast loss, grey levels

    client.select_camera(CameraId.BOTTOM)
    assert client.camera == CameraId.BOTTOM
    frame = wait_for(lambda: (f := client.latest_frame()) is not None and f.camera == CameraId.BOTTOM and f,
                     5.0, "a bottom frame")
    assert frame.image.shape == (240, 320)
    assert emu.config["video:video_channel"] == "1"
    st = client.stats()
    assert st.video_decode_errors == 0 and st.video_dropped_headers == 0


def _raw_navdata(seq, *, magic=navdata.NAVDATA_MAGIC):
    d = navdata.DemoOption(ctrl_state=2 << 16, battery_percent=50, theta_mdeg=0.0, phi_mdeg=0.0, psi_mdeg=0.0,
                           altitude_mm=0, vx_mm_s=0.0, vy_mm_s=0.0, vz_mm_s=0.0, num_frames=0)
    data = navdata.build_packet(state=0, seq=seq, options=(navdata.demo_option(d),))
    return struct.pack("<I", magic) + data[4:]


def test_damaged_navdata_and_video_are_dropped_and_counted(pair):
    """Garbage, truncated, bad-checksum, bad-magic and stale navdata are counted and dropped; video
    garbage, a lying PaVE header and a truncated frame too; the link keeps working; 1 s of silence
    re-sends the start packet."""
    emu, client = pair
    wait_for(lambda: client.configs_pending == 0, 8.0, "the configuration")
    wait_for(client.latest_frame, 5.0, "a frame")
    before = client.stats()
    good = _raw_navdata(10)
    bad_checksum = bytearray(good)
    bad_checksum[40] ^= 0xFF
    for data in (b"\x00garbage", good[:60], bytes(bad_checksum), _raw_navdata(11, magic=0x12345678)):
        emu.inject_navdata(data)
    emu.inject_navdata(_raw_navdata(1))  # well-formed, but its sequence is long past
    frame_before = wait_for(client.latest_frame, 2.0, "a frame")
    emu.inject_video(b"\xde\xad\xbe\xef" * 50)
    lying = bytearray(b"PaVE" + bytes(60))
    lying[5] = 4
    struct.pack_into("<HI", lying, 6, 64, 1 << 30)
    emu.inject_video(bytes(lying))
    whole = video.H264Encoder().encode(np.zeros((360, 640), np.uint8), timestamp_ms=0)[0]
    emu.inject_video(whole[:64 + 40])  # truncated: its header claims bytes the next frames supply
    wait_for(lambda: client.stats().navdata_malformed - before.navdata_malformed >= 4, 2.0, "malformed counted")
    client.poll_navdata()
    assert collect(client, 0.5), "navdata stopped after the damage"
    frame_after = wait_for(lambda: (f := client.latest_frame()) is not None and f.seq > frame_before.seq and f,
                           3.0, "a frame after the damage")
    assert frame_after.image.shape == (360, 640)
    after = client.stats()
    assert after.navdata_malformed - before.navdata_malformed == 4
    assert after.navdata_stale - before.navdata_stale == 1
    assert after.video_garbage_bytes - before.video_garbage_bytes >= 200
    assert after.video_dropped_headers - before.video_dropped_headers == 2  # the lying header, the truncated frame

    triggers = emu.triggers
    emu.pause_navdata(True)
    wait_for(lambda: emu.triggers > triggers, 3.0, "the start packet re-sent after silence")
    emu.pause_navdata(False)
    client.poll_navdata()
    assert collect(client, 0.5), "navdata did not resume"


def _newest_datagram(sock):
    """Empty the socket's queue and wait for the next datagram (the current state)."""
    sock.setblocking(False)
    try:
        while True:
            sock.recvfrom(4096)
    except BlockingIOError:
        pass
    sock.settimeout(0.5)
    return sock.recvfrom(4096)[0]


def test_watchdog_lands_the_drone_when_the_client_goes_silent(pair):
    """After take-off the client stops sending: bit 30 at once, COM_LOST and a landing after 2 s."""
    emu, client = pair
    client.takeoff()
    wait_for(lambda: any(s.control_state == ControlState.HOVERING for s in client.poll_navdata()), 8.0, "hovering")
    client.close()  # the AT thread stops: silence
    t_silent = time.monotonic()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(0.5)
    try:
        listener.sendto(navdata.NAVDATA_TRIGGER, ("127.0.0.1", emu.ports.navdata))
        state = navdata.parse_packet(listener.recvfrom(4096)[0]).state
        assert state & StateBit.COM_WATCHDOG and state & StateBit.FLYING
        assert not emu.snapshot().com_lost
        wait_for(lambda: emu.snapshot().com_lost, 3.5, "the com-lost landing")
        assert time.monotonic() - t_silent > 1.9
        wait_for(lambda: emu.snapshot().control_state == ControlState.LANDED, 6.0, "landed")
        assert emu.snapshot().position[2] < 0.05
        _newest_datagram(listener)
        # navdata lags the truth by its delay and the 15 Hz period: the landed packet follows soon
        wait_for(lambda: (st := navdata.parse_packet(listener.recvfrom(4096)[0]).state) & StateBit.COM_LOST
                 and not st & StateBit.FLYING, 1.0, "navdata saying com lost, landed")
    finally:
        listener.close()


def test_emulator_sequence_rules_and_config_sessions(lab):
    """Lower sequences are ignored, sequence 1 resets, >1024 characters is rejected whole, a CONFIG
    with another session's ids is refused (no ACK)."""
    with ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=2) as emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dest = ("127.0.0.1", emu.ports.at)
        ids = at.ConfigIds("0000beef", "00000001", "00000002")
        other = at.ConfigIds("0000cafe", "00000001", "00000002")
        try:
            def send(text):
                s.sendto(text.encode(), dest)
                time.sleep(0.05)

            send(f'AT*CONFIG_IDS=10,"{ids.session}","{ids.user}","{ids.application}"\r'
                 f'AT*CONFIG=11,"custom:session_id","{ids.session}"\r')
            send(f"AT*REF=20,{at.REF_BASE | at.REF_TAKEOFF}\r")
            send(f"AT*REF=12,{at.REF_BASE}\r")  # stale: ignored, the take-off stands
            assert emu.at_ignored_seq == 1
            wait_for(lambda: emu.snapshot().control_state == ControlState.TAKING_OFF, 2.0, "taking off")
            send(f'AT*CONFIG_IDS=21,"{other.session}","{other.user}","{other.application}"\r'
                 f'AT*CONFIG=22,"general:navdata_demo","FALSE"\r')
            assert emu.configs_refused == 1 and "general:navdata_demo" not in emu.config
            send("AT*COMWDG=23\r" * 100)  # 1300 characters
            assert emu.at_rejected == 1
            send(f"AT*REF=1,{at.REF_BASE}\r")  # sequence 1 resets: the land is obeyed
            wait_for(lambda: emu.snapshot().control_state in (ControlState.LANDING, ControlState.LANDED), 2.0,
                     "landing after the reset")
            assert emu.command_counts["REF"] == 2
        finally:
            s.close()


def test_full_navdata_mode_rate_and_accelerometers(lab):
    """navdata_demo FALSE: ~200 Hz packets with the phys-measures option; specific force converted
    from FRD milli-g to FLU m/s^2 (about +g on az at rest), equal to what the emulator encoded."""
    with ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=4) as emu:
        p = emu.ports
        client = ArDroneClient(clock=WallClock(), lab=lab, session_id=7, link=ArDroneLink(
            host="127.0.0.1", at_port=p.at, navdata_port=p.navdata, video_port=p.video, navdata_demo=False,
            video=False))
        try:
            wait_for(lambda: client.configs_pending == 0, 8.0, "the configuration")
            assert emu.config["general:navdata_demo"] == "FALSE"
            assert int(emu.config["general:navdata_options"]) == 0b1011  # demo, time, phys_measures
            client.poll_navdata()
            samples = collect(client, 1.0)
        finally:
            client.close()
        assert 150 <= len(samples) <= 215  # 200 Hz for 1 s, with a loaded runner's scheduling
        assert not any(s.state & StateBit.NAVDATA_DEMO for s in samples)
        sent = dict(emu.recorded_samples())
        for s in samples:
            truth = sent[s.seq]
            assert (s.ax, s.ay, s.az) == pytest.approx((truth.ax, truth.ay, truth.az), abs=1e-4)  # float32 mg
        assert np.mean([s.az for s in samples]) == pytest.approx(9.81, abs=0.1)  # at rest on the floor
        assert abs(np.mean([s.ax for s in samples])) < 0.1


def test_a_second_emergency_request_does_not_toggle_the_motors_back_on(pair):
    """The REF emergency bit toggles: once navdata reports EMERGENCY, another emergency() (a
    second failsafe asking in the same second) sends no new pulse and the motors stay cut."""
    emu, client = pair
    client.emergency()
    wait_for(lambda: any(s.emergency for s in client.poll_navdata()), 3.0, "the EMERGENCY bit")
    time.sleep(0.4)  # the first pulse has ended: a new one would be a rising edge
    client.emergency()
    time.sleep(0.6)
    assert emu.sim.firmware.emergency
    assert all(s.emergency for s in client.poll_navdata())


def test_emergency_cuts_and_the_toggle_clears_it(pair):
    """emergency() raises the EMERGENCY state bit (motors cut); the same toggle on the ground clears it."""
    emu, client = pair
    client.emergency()
    wait_for(lambda: any(s.emergency for s in client.poll_navdata()), 3.0, "the EMERGENCY bit")
    assert emu.sim.firmware.emergency
    time.sleep(0.4)  # the pulse ends (bit 8 low) so the next toggle is a new rising edge
    client.reset_emergency()
    wait_for(lambda: (n := client.poll_navdata()) and not n[-1].emergency, 3.0, "the emergency cleared")
    assert emu.command_counts["REF"] > 10


def test_executive_session_builds_the_client_from_the_environment(lab, monkeypatch):
    """``--drone ardrone``: open_session's factory builds an ArDroneClient that, pointed at the
    emulator by LABDRONE_ARDRONE_HOST/_PORT_BASE, configures the link and delivers navdata."""
    from labdrone.executive.session import open_session

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    base = probe.getsockname()[1]  # free now; the emulator takes base .. base + 2 at once
    probe.close()
    try:
        emu = ArDroneEmulator(lab, ports=EmulatorPorts.from_base(base), seed=5).start()
    except OSError:
        pytest.skip(f"ports {base}..{base + 2} were taken meanwhile")
    monkeypatch.setenv("LABDRONE_ARDRONE_HOST", "127.0.0.1")
    monkeypatch.setenv("LABDRONE_ARDRONE_PORT_BASE", str(base))
    try:
        session = open_session("ardrone")
        try:
            drone = session.services.drone
            assert isinstance(drone, ArDroneClient) and not session.simulated
            assert (drone.link.navdata_port, drone.link.at_port) == (base, base + 2)
            wait_for(lambda: drone.configs_pending == 0, 8.0, "the configuration")
            assert wait_for(drone.poll_navdata, 2.0, "navdata")
        finally:
            session.close()
    finally:
        emu.close()


class _DeafEmulator(ArDroneEmulator):
    """A drone that takes CONFIG commands but never acknowledges them."""

    def _on_config(self, key, value, ids):
        self.configs_refused += 1


def test_configs_without_ack_are_retried_then_counted_failed(lab):
    """No ACK: each CONFIG is re-sent config_retries times, then given up and counted; the link lives on."""
    with _DeafEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=6) as emu:
        p = emu.ports
        client = ArDroneClient(clock=WallClock(), lab=lab, link=ArDroneLink(
            host="127.0.0.1", at_port=p.at, navdata_port=p.navdata, video_port=p.video, video=False,
            ack_timeout_s=0.1, config_retries=1))
        try:
            wait_for(lambda: client.stats().configs_failed >= 3, 5.0, "three configs given up")
            st = client.stats()
            assert st.configs_acked == 0
            assert st.last_error.startswith("no ACK for ") and "after 2 attempts" in st.last_error
            assert emu.command_counts["CONFIG"] >= 2 * st.configs_failed  # first try + one retry each
            assert st.navdata_bootstrap > 0 and st.navdata_malformed == 0  # still listening
        finally:
            client.close()
