"""A loopback AR.Drone 2.0: the real wire protocol in front of the simulator's physics.

`ArDroneEmulator` listens where the drone does (UDP 5556 AT commands, UDP 5554 navdata, TCP 5555
video; ``port_base`` moves all three for tests) and runs a `labdrone.drone.sim.SimDrone` in wall-
clock time: a physics thread steps it every ~5 ms, takes its navdata (sent as demo packets at
15 Hz, or full ones with the time and phys-measures options at the simulator's 200 Hz) and its
frames (encoded to H.264 with PyAV and framed in PaVE on the TCP stream by a video thread).

What it honours, as the firmware does (reference/ardrone2-protocol.md):
- AT syntax, packets over 1024 characters or malformed rejected whole; sequence numbers: a
  command below the last accepted one is ignored, sequence 1 resets, so does 2 s of silence;
- AT*REF take-off (rising edge of bit 9 while landed), land (bit 9 clear while airborne),
  emergency toggle (rising edge of bit 8: cut the motors in the air, clear the emergency on the
  ground); AT*PCMD / AT*PCMD_MAG (signs converted back by `at.command_from_pcmd`);
- the navdata bootstrap: a client sends ``01 00 00 00``, gets bootstrap packets (state bit 11,
  header and checksum only) until it configures ``general:navdata_demo``;
- AT*CONFIG after AT*CONFIG_IDS (once a ``custom:session_id`` is set, the ids must match, or the
  CONFIG is refused without an ACK); an accepted CONFIG sets the command-ACK state bit until
  AT*CTRL=5; keys applied: general:navdata_demo, general:navdata_options (every option of tags
  0..27 asked for is sent with its real size: demo, time, phys-measures and the altitude option's
  vision/raw altitudes from the simulator, the others zero-filled: emulator_navdata.py),
  general:com_watchdog, video:video_channel, control:euler_angle_max / control_vz_max /
  control_yaw (the simulated firmware's scaling); every key is recorded in `config`;
- the com watchdog (timings from the lab's ``[sim.command]``): no AT traffic for ``watchdog_s``
  (50 ms) sets state bit 30; after ``hover_after_s`` (0.25 s) the drone stops obeying the last
  PCMD and hovers; after ``lost_s`` (2 s, or ``general:com_watchdog`` if configured) it sets
  COM_LOST and lands.

The FTP server of TCP 5551 serves ``version.txt`` (``firmware_version``), read-only
(`ftp_responder.FtpResponder`). Beyond the drone, emulator only: the simulator's ground truth
(`truth_arrays`) on TCP ``port_base + 4`` (`truth_channel.TruthServer`, opened by `main`), which
``labdrone run --drone ardrone`` reads for its centring and landing figures.

Not emulated: the configuration file on TCP 5559 (AT*CTRL=4 is accepted and ignored), the
control port 5559, tag detection, magnetometer calibration (AT*CALIB is counted only).

Run standalone: ``python -m labdrone.drone.ardrone2.emulator --port-base 15554``; then
``labdrone run ... --drone ardrone`` against 127.0.0.1 with the same ports.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Command, ControlState, Frame, NavdataSample, StateBit
from labdrone.lab import LabConfig

from . import at, navdata, video
from .emulator_navdata import compose_packet
from .errors import ProtocolError
from .ftp_responder import FtpResponder
from .truth_channel import TRUTH_PORT_OFFSET, TruthServer

__all__ = ["EmulatorPorts", "EmulatorSnapshot", "ArDroneEmulator", "main"]

_STEP_S = 0.005
_RECORD_SAMPLES = 4000  # navdata samples kept in `sent_samples` (20 s at 200 Hz)
_RECORD_IMAGES = 60  # source images kept in `sent_images` (2 s of video)
_DEMO_RATE_HZ = 15.0
_WATCHDOG_BIT_S = 0.05
_HOVER_AFTER_S = 0.25
_SEQ_RESET_S = 2.0
_LINK_BITS = StateBit.COM_WATCHDOG | StateBit.COM_LOST | StateBit.COMMAND_ACK | StateBit.NAVDATA_DEMO \
    | StateBit.NAVDATA_BOOTSTRAP


@dataclass(frozen=True)
class EmulatorPorts:
    """Where the emulator listens: ``at`` (UDP), ``navdata`` (UDP), ``video`` (TCP), ``ftp`` (TCP)."""

    host: str
    at: int
    navdata: int
    video: int
    ftp: int = 0

    @classmethod
    def from_base(cls, base: int, *, host: str = "127.0.0.1") -> "EmulatorPorts":
        """The drone's layout shifted: navdata ``base``, video ``base + 1``, AT ``base + 2``, FTP
        ``base - 3`` (5554/5555/5556/5551 for ``base`` 5554)."""
        return cls(host=host, at=base + 2, navdata=base, video=base + 1, ftp=base - 3)


@dataclass(frozen=True)
class EmulatorSnapshot:
    """The emulated drone now, for tests and the console (truth, not what navdata says).

    Attributes
    ----------
    t : float
        Emulator time (s since start).
    position : ndarray (3,)
        World position (m).
    velocity : ndarray (3,)
        World velocity (m/s).
    yaw : float
        rad, z-up.
    control_state : ControlState
    command : Command
        The PCMD the firmware is obeying.
    com_lost : bool
        The watchdog declared the link lost (it lands).
    """

    t: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    yaw: float
    control_state: ControlState
    command: Command
    com_lost: bool


def _camera_from_channel(value: str) -> CameraId | None:
    return {"0": CameraId.FRONT, "1": CameraId.BOTTOM}.get(value.strip())


class ArDroneEmulator:
    """The emulated drone; `start` opens the sockets and threads, `close` stops them.

    Parameters
    ----------
    lab : LabConfig
        The simulated room and drone (its ``[sim]`` section: physics, sensor errors, the Wi-Fi
        link's delays and losses).
    ports : EmulatorPorts
        Where to listen; port 0 picks a free one (read the bound ports from `ports` after `start`).
    seed : int
        Seed of the simulation.
    gop : int
        Video frames between two IDR frames.
    clock : callable
        Monotonic seconds (the drone's own time base).
    firmware_version : str
        What ``version.txt`` says on the FTP port (the options sent are 2.4.8's).
    """

    def __init__(self, lab: LabConfig, *, ports: EmulatorPorts | None = None, seed: int = 0, gop: int = 15,
                 clock: Callable[[], float] = time.monotonic, firmware_version: str = "2.4.8") -> None:
        from labdrone.drone.sim import SimDrone  # the simulator is only needed when emulating

        self._requested_ports = ports if ports is not None else EmulatorPorts.from_base(5554, host="0.0.0.0")
        self.ports = self._requested_ports
        # A real AR.Drone's images carry its lens distortion and the client undistorts them
        # (the tracker is built for a real camera): render them distorted, whatever the lab's
        # render_distortion (which only says what the simulator behind `--drone sim` renders).
        lab = dataclasses.replace(lab, front_camera=dataclasses.replace(lab.front_camera, render_distortion=True),
                                  bottom_camera=dataclasses.replace(lab.bottom_camera, render_distortion=True))
        self.sim = SimDrone(lab, seed=seed, t0=0.0)
        self._lab = lab
        self._gop = gop
        self._ftp = FtpResponder({"version.txt": f"{firmware_version}\n".encode()}, host=self.ports.host,
                                 port=self.ports.ftp)
        self._clock = clock
        self._t0 = clock()
        self._lock = threading.RLock()  # guards the simulation and the firmware-side state below
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # firmware-side state (under _lock)
        self._last_at_t = 0.0
        self._last_seq = 0
        self._ref_takeoff = False
        self._ref_emergency = False
        self._command = Command.hover_command()
        self._hovering_for_watchdog = False
        self._com_lost = False
        link = lab.sim.command if lab.sim is not None else None  # the firmware's watchdog timings
        self._watchdog_bit_s = link.watchdog_s if link is not None else _WATCHDOG_BIT_S
        self._hover_after_s = link.hover_after_s if link is not None else _HOVER_AFTER_S
        self._lost_s = link.lost_s if link is not None else 2.0
        self._ack = False
        self._demo: bool | None = None  # None: bootstrap
        self._options_mask: int | None = None
        self._session: str | None = None
        self._pending_ids: tuple[str, str, str] | None = None
        self._nav_seq = 0
        self._next_demo_t = 0.0
        self._nav_dest: tuple[str, int] | None = None
        self._video_frame: Frame | None = None
        self._video_ready = threading.Condition()
        self._video_conn: socket.socket | None = None
        self._video_send_lock = threading.Lock()
        self._new_video_client = False
        self._navdata_paused = False
        self._frame_number = 0
        self.config: dict[str, str] = {}
        self._sent_samples: collections.deque[tuple[int, NavdataSample]] = collections.deque(maxlen=_RECORD_SAMPLES)
        self._sent_images: collections.deque[tuple[int, NDArray[np.uint8]]] = collections.deque(maxlen=_RECORD_IMAGES)
        # counters
        self.at_packets = 0
        self.at_rejected = 0
        self.at_ignored_seq = 0
        self.configs_refused = 0
        self.navdata_sent = 0
        self.triggers = 0
        self.video_frames_sent = 0
        self.command_counts: dict[str, int] = {}

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> "ArDroneEmulator":
        """Bind the three sockets and start the threads."""
        p = self._requested_ports
        self._at_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._at_sock.bind((p.host, p.at))
        self._at_sock.settimeout(0.05)
        self._nav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nav_sock.bind((p.host, p.navdata))
        self._nav_sock.settimeout(0.05)
        self._video_listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._video_listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._video_listener.bind((p.host, p.video))
        self._video_listener.listen(1)
        self._video_listener.settimeout(0.05)
        self._ftp.start(any_port_if_taken=True)  # auxiliary: read the bound port from `ports`
        self.ports = EmulatorPorts(host=p.host, at=self._at_sock.getsockname()[1],
                                   navdata=self._nav_sock.getsockname()[1],
                                   video=self._video_listener.getsockname()[1], ftp=self._ftp.port)
        self._t0 = self._clock()
        for name, target in (("at", self._at_loop), ("navdata-in", self._trigger_loop),
                             ("physics", self._physics_loop), ("video-accept", self._accept_loop),
                             ("video-encode", self._video_loop)):
            th = threading.Thread(target=target, name=f"ardrone-emulator-{name}", daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def close(self) -> None:
        """Stop the threads and close the sockets (idempotent)."""
        self._stop.set()
        with self._video_ready:
            self._video_ready.notify_all()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        self._ftp.close()
        for s in (getattr(self, "_at_sock", None), getattr(self, "_nav_sock", None),
                  getattr(self, "_video_listener", None), self._video_conn):
            if s is not None:
                s.close()
        self._video_conn = None

    def __enter__(self) -> "ArDroneEmulator":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- for tests ---------------------------------------------------------------------------------

    def now(self) -> float:
        """Emulator time (s since `start`)."""
        return self._clock() - self._t0

    def snapshot(self) -> EmulatorSnapshot:
        """The true state of the emulated drone now."""
        with self._lock:
            s = self.sim.plant.state
            return EmulatorSnapshot(t=self.sim.t, position=s.position.copy(), velocity=s.velocity.copy(),
                                    yaw=s.yaw, control_state=self.sim.firmware.control_state,
                                    command=self.sim.firmware.command, com_lost=self._com_lost)

    def truth_arrays(self) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]:
        """(emulator time s, t (N,), states (N, 10), control-state codes (N,)): copies of the
        simulator's ground truth, what `truth_channel.TruthServer` serves."""
        with self._lock:
            truth = self.sim.truth
            return self.now(), truth.t.copy(), truth.states.copy(), truth.control_state_codes.copy()

    def recorded_samples(self) -> list[tuple[int, NavdataSample]]:
        """(navdata sequence, the simulator's sample it encoded) of the latest packets sent."""
        with self._lock:
            return list(self._sent_samples)

    def recorded_image(self, frame_number: int) -> NDArray[np.uint8] | None:
        """The source image of PaVE frame ``frame_number`` if still recorded."""
        with self._lock:
            for n, image in self._sent_images:
                if n == frame_number:
                    return image
        return None

    def pause_navdata(self, paused: bool) -> None:
        """Stop (or resume) sending navdata, as a drone whose stream stalled."""
        with self._lock:
            self._navdata_paused = bool(paused)

    def inject_navdata(self, data: bytes) -> None:
        """Send raw bytes to the navdata client as if they were a packet (fault injection)."""
        with self._lock:
            dest = self._nav_dest
        if dest is not None:
            self._nav_sock.sendto(data, dest)

    def inject_video(self, data: bytes) -> None:
        """Write raw bytes into the video stream between two frames (fault injection)."""
        with self._video_send_lock:
            if self._video_conn is not None:
                self._video_conn.sendall(data)

    # -- AT commands -------------------------------------------------------------------------------

    def _at_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self._at_sock.recvfrom(4096)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            self._on_at_packet(data)

    def _on_at_packet(self, data: bytes) -> None:
        with self._lock:
            t = self.now()
            self.at_packets += 1
            try:
                messages = at.parse_packet(data)
            except ProtocolError:
                self.at_rejected += 1
                return
            if t - self._last_at_t > _SEQ_RESET_S:
                self._last_seq = 0
            self._last_at_t = t
            self._on_traffic()
            for m in messages:
                if m.seq == 1:
                    self._last_seq = 0
                if m.seq < self._last_seq:
                    self.at_ignored_seq += 1
                    continue
                self._last_seq = m.seq
                self.command_counts[m.name] = self.command_counts.get(m.name, 0) + 1
                try:
                    self._apply(m)
                except ProtocolError:
                    self.at_rejected += 1

    def _on_traffic(self) -> None:
        """AT traffic after a silence: obey PCMD again (the watchdog's hover ends)."""
        if self._hovering_for_watchdog:
            self._hovering_for_watchdog = False
            self.sim.send(self._command)

    def _apply(self, m: at.AtMessage) -> None:
        fw = self.sim.firmware
        if m.name == "REF":
            bits = m.int_arg(0)
            takeoff, emergency = bool(bits & at.REF_TAKEOFF), bool(bits & at.REF_EMERGENCY)
            if emergency and not self._ref_emergency:
                if fw.emergency and not fw.motors_on:
                    self.sim.reset_emergency()
                else:
                    self.sim.emergency()
            elif takeoff and not self._ref_takeoff and fw.control_state == ControlState.LANDED:
                self._com_lost = False
                self.sim.takeoff()
            elif not takeoff and fw.motors_on and fw.control_state != ControlState.LANDING:
                self.sim.land()
            self._ref_takeoff, self._ref_emergency = takeoff, emergency
        elif m.name in ("PCMD", "PCMD_MAG"):
            self._command = at.command_from_pcmd(m.int_arg(0), m.float_arg(1), m.float_arg(2),
                                                 m.float_arg(3), m.float_arg(4))
            self.sim.send(self._command)
        elif m.name == "CONFIG_IDS":
            if len(m.args) != 3:
                raise ProtocolError(f"AT*CONFIG_IDS seq {m.seq}: expected 3 ids; got {len(m.args)}")
            self._pending_ids = (m.args[0], m.args[1], m.args[2])
        elif m.name == "CONFIG":
            if len(m.args) != 2:
                raise ProtocolError(f"AT*CONFIG seq {m.seq}: expected key and value; got {len(m.args)} arguments")
            ids, self._pending_ids = self._pending_ids, None
            self._on_config(m.args[0], m.args[1], ids)
        elif m.name == "CTRL":
            if m.int_arg(0) == at.CTRL_ACK:
                self._ack = False
        # FTRIM, CALIB, COMWDG: counted; any traffic already fed the watchdog

    def _on_config(self, key: str, value: str, ids: tuple[str, str, str] | None) -> None:
        opening = key == "custom:session_id" and ids is not None and ids[0] == value
        if self._session is not None and not opening and (ids is None or ids[0] != self._session):
            self.configs_refused += 1
            return
        self.config[key] = value
        self._ack = True
        if key == "custom:session_id":
            self._session = None if value == "-all" else value
        elif key == "general:navdata_demo":
            self._demo = value.upper() == "TRUE"
        elif key == "general:navdata_options":
            self._options_mask = int(value)
        elif key == "general:com_watchdog":
            self._lost_s = float(value)
        elif key == "video:video_channel":
            camera = _camera_from_channel(value)
            if camera is not None:
                self.sim.select_camera(camera)
        elif key in ("control:euler_angle_max", "control:control_vz_max", "control:control_yaw"):
            fw = self.sim.firmware
            v = float(value)
            field = {"control:euler_angle_max": ("euler_angle_max", v),
                     "control:control_vz_max": ("control_vz_max", v / 1000.0),  # mm/s on the wire
                     "control:control_yaw": ("control_yaw", v)}[key]
            fw.limits = replace(fw.limits, **{field[0]: field[1]})

    # -- navdata -------------------------------------------------------------------------------------

    def _trigger_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._nav_sock.recvfrom(64)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            if data[:4] == navdata.NAVDATA_TRIGGER:
                with self._lock:
                    self.triggers += 1
                    self._nav_dest = addr

    def _state_bits(self, sample_state: StateBit, t: float) -> int:
        bits = int(sample_state) & ~int(_LINK_BITS)
        if t - self._last_at_t > self._watchdog_bit_s:
            bits |= StateBit.COM_WATCHDOG
        if self._com_lost:
            bits |= StateBit.COM_LOST
        if self._ack:
            bits |= StateBit.COMMAND_ACK
        if self._demo is None:
            bits |= StateBit.NAVDATA_BOOTSTRAP
        elif self._demo:
            bits |= StateBit.NAVDATA_DEMO
        return bits

    def _packet(self, s: NavdataSample, t: float) -> bytes:
        self._nav_seq += 1
        self._sent_samples.append((self._nav_seq, s))
        return compose_packet(s, seq=self._nav_seq, state=self._state_bits(s.state, t), demo=self._demo,
                              options_mask=self._options_mask, num_frames=self.video_frames_sent)

    # -- physics -------------------------------------------------------------------------------------

    def _watchdog(self, t: float) -> None:
        silent = t - self._last_at_t
        cs = self.sim.firmware.control_state
        if silent > self._hover_after_s and not self._hovering_for_watchdog:
            self._hovering_for_watchdog = True
            self.sim.send(Command.hover_command())
        if silent > self._lost_s and cs.airborne and cs != ControlState.LANDING and not self._com_lost:
            self._com_lost = True
            self.sim.land()

    def _physics_loop(self) -> None:
        while not self._stop.wait(_STEP_S):
            packets = []
            with self._lock:
                t = self.now()
                self._watchdog(t)
                self.sim.step_to(t)
                samples = self.sim.poll_navdata()
                dest = None if self._navdata_paused else self._nav_dest
                if dest is not None and samples:
                    if self._demo is not False:  # demo and bootstrap: ~15 Hz, the newest sample
                        if t >= self._next_demo_t:
                            self._next_demo_t = max(self._next_demo_t + 1.0 / _DEMO_RATE_HZ, t)
                            packets.append(self._packet(samples[-1], t))
                    else:
                        packets.extend(self._packet(s, t) for s in samples)
                frame = self.sim.latest_frame() if self._video_conn is not None else None
            for p in packets:
                try:
                    self._nav_sock.sendto(p, dest)
                    self.navdata_sent += 1
                except OSError:
                    break
            if frame is not None:
                with self._video_ready:
                    self._video_frame = frame
                    self._video_ready.notify()

    # -- video ---------------------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._video_listener.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._video_send_lock:
                if self._video_conn is not None:
                    self._video_conn.close()
                self._video_conn = conn
                self._new_video_client = True

    def _video_loop(self) -> None:
        encoder = None
        while not self._stop.is_set():
            with self._video_ready:
                while self._video_frame is None and not self._stop.is_set():
                    self._video_ready.wait(0.1)
                frame, self._video_frame = self._video_frame, None
            if frame is None:
                continue
            with self._video_send_lock:
                if self._new_video_client or encoder is None:  # a new client starts at an IDR
                    encoder = video.H264Encoder(rate_hz=30.0, gop=self._gop,
                                                first_frame_number=self._frame_number + 1)
                    self._new_video_client = False
                conn = self._video_conn
            if conn is None:
                continue
            chunks = encoder.encode(frame.image, timestamp_ms=int(round(frame.t_capture * 1000.0)))
            self._frame_number = encoder.frame_number
            if chunks:
                with self._lock:
                    self._sent_images.append((encoder.frame_number, frame.image))
            with self._video_send_lock:
                try:
                    for c in chunks:
                        conn.sendall(c)
                        self.video_frames_sent += 1
                except OSError:
                    if self._video_conn is conn:
                        self._video_conn.close()
                        self._video_conn = None


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Command line: serve the emulator until interrupted (SIGINT or SIGTERM)."""
    from labdrone.lab import default_lab_path, load_lab

    parser = argparse.ArgumentParser(prog="python -m labdrone.drone.ardrone2.emulator",
                                     description="Loopback AR.Drone 2.0 emulator driven by the simulator.")
    parser.add_argument("--port-base", type=int, default=5554,
                        help="navdata UDP port; video TCP is +1, AT UDP +2, FTP TCP -3 (default 5554: the drone's)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--lab", default=None, help="lab description (default: the shipped trees/lab.toml)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--truth-port", type=int, default=None,
                        help="TCP port of the ground-truth side channel (emulator only; default port base + "
                             f"{TRUTH_PORT_OFFSET}; 0: none)")
    args = parser.parse_args(argv)
    lab = load_lab(args.lab if args.lab is not None else default_lab_path())
    emulator = ArDroneEmulator(lab, ports=EmulatorPorts.from_base(args.port_base, host=args.host), seed=args.seed)
    signal.signal(signal.SIGTERM, _interrupt)  # a supervisor's stop ends it like Ctrl-C: sockets closed
    truth_port = args.port_base + TRUTH_PORT_OFFSET if args.truth_port is None else args.truth_port
    truth = TruthServer(emulator.truth_arrays, emulator.now, host=args.host, port=truth_port) if truth_port else None
    with emulator:
        if truth is not None:
            truth.start()
        p = emulator.ports
        print(f"AR.Drone 2.0 emulator on {p.host}: AT udp {p.at}, navdata udp {p.navdata}, video tcp {p.video}, "
              f"ftp tcp {p.ftp}" + (f", ground truth tcp {truth.port} (emulator only)" if truth else ""), flush=True)
        try:
            while True:
                time.sleep(1.0)
                s = emulator.snapshot()
                print(f"t {s.t:7.1f} s  {s.control_state.name:<10} z {s.position[2]:5.2f} m  "
                      f"AT packets {emulator.at_packets}  navdata sent {emulator.navdata_sent}  "
                      f"frames {emulator.video_frames_sent}", flush=True)
        except KeyboardInterrupt:
            pass
        finally:
            if truth is not None:
                truth.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
