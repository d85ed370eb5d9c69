"""`ArDroneClient`: the real AR.Drone 2.0 behind `labdrone.drone.interface.Drone`.

Three threads, each owning its socket (reference/ardrone2-protocol.md):

- **AT sender** (UDP 5556): every ``at_period_s`` (30 ms) one packet with AT*REF (take-off /
  land / emergency pulse) and the current AT*PCMD, plus AT*COMWDG while navdata shows the com-
  watchdog bit, plus the configuration dance: AT*CONFIG_IDS + AT*CONFIG, wait for the
  command-ACK state bit, then AT*CTRL=5 until it clears (``ack_timeout_s`` each way; a CONFIG
  without an ACK is re-sent ``config_retries`` times, then counted as failed).
- **Navdata receiver** (UDP 5554): sends ``01 00 00 00`` to start the stream and again after
  ``navdata_timeout_s`` of silence; a bootstrap packet (state bit 11) queues
  ``general:navdata_demo``; malformed packets (`navdata.NavdataParser` raises) are dropped and
  counted, so are packets whose sequence is not above the last one.
- **Video receiver** (TCP 5555): connects (and reconnects), cuts the stream into PaVE frames,
  decodes H.264 from an IDR on (grayscale by default, ``color=True`` for BGR); corrupt headers and
  undecodable payloads are dropped and counted.

Times are on the executive's clock handed in (``clock.now()``): ``t_received`` is the arrival,
``t_capture = t_received - delay`` with the navdata/video delays of `ArDroneLink` (by default the
lab's ``[sim.navdata] delay_s`` / ``[sim.video] delay_s``, else 40 ms / 75 ms, tum_ardrone's).

With ``recorder=`` (a `recording.RawRecorder`) every navdata datagram and video ``recv`` is
handed to it as received, and what ``poll_navdata`` / ``latest_frame`` return is noted: the raw
record a replay (`replay.ReplayDrone`) flies again.

Where to find the drone: `ArDroneLink` (link.py; default 192.168.1.1, ports 5554/5555/5556). Without one,
``LABDRONE_ARDRONE_HOST`` and ``LABDRONE_ARDRONE_PORT_BASE`` (navdata port; video +1, AT +2) are
read once at construction, so ``labdrone run --drone ardrone`` can fly the emulator.
"""

from __future__ import annotations

import collections
import math
import os
import socket
import threading
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Protocol

from labdrone.drone.types import CameraId, Command, Frame, NavdataSample, StateBit

from . import at, navdata, video
from .errors import ProtocolError
from .link import ArDroneLink, LinkStats

if TYPE_CHECKING:
    from labdrone.lab import LabConfig

    from .recording import RawRecorder

__all__ = ["ArDroneClient", "decode_navdata"]

_EMERGENCY_PULSE_S = 0.3  # the REF emergency bit is held this long (repeated over lossy UDP)
_MAX_QUEUED_NAVDATA = 4000  # 20 s at 200 Hz; older samples are dropped if nobody polls


class _Clock(Protocol):
    def now(self) -> float: ...


@dataclass
class _PendingConfig:
    key: str
    value: str
    attempts: int = 0
    phase: str = "clear"  # clear -> send -> wait_ack -> ack -> done
    t_phase: float | None = None


def decode_navdata(parser: navdata.NavdataParser, data: bytes, *, t_received: float,
                   delay_s: float) -> tuple[navdata.NavdataPacket, NavdataSample | None]:
    """One datagram through ``parser`` (which remembers the option layout): the packet and its
    sample (None without a demo option), captured ``delay_s`` before ``t_received``. Raises
    `ProtocolError` for a malformed datagram. The client's reader and the replay share it."""
    packet = parser.parse(data)
    sample = None
    if packet.demo is not None:
        sample = navdata.to_sample(packet, t_capture=t_received - delay_s, t_received=t_received)
    return packet, sample


class ArDroneClient:
    """The AR.Drone 2.0 driver (implements `labdrone.drone.interface.Drone`).

    Parameters
    ----------
    clock : object with ``now() -> float``
        The executive's clock (a `WallClock`); every time stamp comes from it.
    lab : LabConfig or None
        For the firmware limits (``control:*`` configured at start), the cameras (to tell the two
        streams apart by size) and the default delays.
    link : ArDroneLink or None
        Address, ports and link options; None: `ArDroneLink.from_environment`.
    session_id : int or None
        Multi-configuration session (non-zero uint32); None draws one from ``os.urandom``.
    recorder : RawRecorder or None
        Keeps the raw data as received (`labdrone.drone.ardrone2.recording`); closed with the client.
    """

    def __init__(self, *, clock: _Clock, lab: "LabConfig | None" = None, link: ArDroneLink | None = None,
                 session_id: int | None = None, recorder: "RawRecorder | None" = None) -> None:
        self._clock = clock
        self._recorder = recorder
        self.link = link if link is not None else ArDroneLink.from_environment()
        self._navdata_delay, self._video_delay = self.link.delays(lab)
        if session_id is None:
            session_id = int.from_bytes(os.urandom(4), "little") | 1
        self.ids = at.ConfigIds.from_names(session=session_id)
        self._camera_sizes: dict[tuple[int, int], CameraId] = {}
        if lab is not None:
            sizes = {CameraId.FRONT: (lab.front_camera.width, lab.front_camera.height),
                     CameraId.BOTTOM: (lab.bottom_camera.width, lab.bottom_camera.height)}
            if sizes[CameraId.FRONT] != sizes[CameraId.BOTTOM]:
                self._camera_sizes = {v: k for k, v in sizes.items()}
        limits = getattr(lab, "firmware", None)

        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._camera = CameraId.FRONT
        self._command = Command.hover_command()
        self._takeoff = False
        self._emergency_until = -math.inf
        self._navdata: collections.deque[NavdataSample] = collections.deque(maxlen=_MAX_QUEUED_NAVDATA)
        self._frame: Frame | None = None
        self._last_state = StateBit(0)
        self._last_state_t = -math.inf
        self._configs: collections.deque[_PendingConfig] = collections.deque()
        self._counts = collections.Counter[str]()
        self._last_error = ""
        self._video_stats = (0, 0, 0, 0)

        self._queue_config("custom:session_id", self.ids.session)
        self._queue_config("custom:profile_id", self.ids.user)
        self._queue_config("custom:application_id", self.ids.application)
        self._queue_config("general:navdata_demo", "TRUE" if self.link.navdata_demo else "FALSE")
        if not self.link.navdata_demo:
            mask = (1 << navdata.TAG_DEMO) | (1 << navdata.TAG_TIME) | (1 << navdata.TAG_PHYS_MEASURES)
            self._queue_config("general:navdata_options", str(mask))
        if limits is not None:
            self._queue_config("control:euler_angle_max", f"{limits.euler_angle_max:g}")
            self._queue_config("control:control_vz_max", f"{limits.control_vz_max * 1000.0:g}")  # mm/s
            self._queue_config("control:control_yaw", f"{limits.control_yaw:g}")
        self._queue_config("video:video_channel", "0")

        self._at_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._bind_navdata_socket()
        self._nav_sock.settimeout(0.1)
        self._video_sock: socket.socket | None = None
        if recorder is not None:
            recorder.describe_drone(self.description())
        self._threads = [threading.Thread(target=self._at_loop, name="ardrone-at", daemon=True),
                         threading.Thread(target=self._navdata_loop, name="ardrone-navdata", daemon=True)]
        if self.link.video:
            self._threads.append(threading.Thread(target=self._video_loop, name="ardrone-video", daemon=True))
        for th in self._threads:
            th.start()

    def _bind_navdata_socket(self) -> None:
        port = self.link.local_navdata_port
        if port is None:
            port = 0 if self.link.on_loopback else self.link.navdata_port
        try:
            self._nav_sock.bind(("", port))
        except OSError as exc:
            self._last_error = f"navdata: cannot bind UDP port {port} ({exc}); using a free port"
            self._nav_sock.bind(("", 0))

    # -- the Drone interface ---------------------------------------------------------------------

    @property
    def camera(self) -> CameraId:
        """The camera last selected (frames are labelled by their size when the two differ)."""
        return self._camera

    def takeoff(self) -> None:
        with self._lock:
            self._takeoff = True

    def land(self) -> None:
        with self._lock:
            self._takeoff = False

    def emergency(self) -> None:
        """Cut the motors: hold the REF emergency bit for a moment (the firmware toggles on its
        rising edge).

        The bit is a toggle, so a drone whose newest navdata already reports EMERGENCY is left
        alone: several failsafes (the ground kill switch, the tree's MotorsOff) may ask in the same
        second, and a second pulse would clear the emergency and let the motors restart.
        """
        with self._lock:
            self._takeoff = False
            if self._last_state & StateBit.EMERGENCY:
                return
            self._emergency_until = self._clock.now() + _EMERGENCY_PULSE_S

    def reset_emergency(self) -> None:
        """Clear an emergency once on the ground: the same REF toggle (not in the Drone interface,
        as `SimDrone.reset_emergency`); does nothing when no emergency is reported."""
        with self._lock:
            if not self._last_state & StateBit.EMERGENCY:
                return
            self._emergency_until = self._clock.now() + _EMERGENCY_PULSE_S

    def send(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"ArDroneClient.send: expected a labdrone.drone.types.Command; got {type(command).__name__}")
        with self._lock:
            self._command = command

    def select_camera(self, camera: CameraId) -> None:
        """Queue ``video:video_channel`` (0 front, 1 bottom); asking for the current camera again
        sends nothing."""
        if not isinstance(camera, CameraId):
            raise TypeError(f"ArDroneClient.select_camera: expected a CameraId; got {camera!r}")
        if camera == self._camera:
            return
        self._camera = camera
        self._queue_config("video:video_channel", "0" if camera == CameraId.FRONT else "1")

    def poll_navdata(self) -> list[NavdataSample]:
        with self._lock:
            out = list(self._navdata)
            self._navdata.clear()
        if self._recorder is not None:
            self._recorder.drained_navdata(out)
        return out

    def latest_frame(self) -> Frame | None:
        with self._lock:
            frame, self._frame = self._frame, None
        if self._recorder is not None:
            self._recorder.took_frame(frame)
        return frame

    def close(self) -> None:
        """Stop the three threads and close the sockets (idempotent). Does not land."""
        self._stop.set()
        sock = self._video_sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=2.0)
        for s in (self._at_sock, self._nav_sock, self._video_sock):
            if s is not None:
                s.close()
        if self._recorder is not None:
            self._recorder.close(link_stats=asdict(self.stats()))

    # -- observability -----------------------------------------------------------------------------

    def stats(self) -> LinkStats:
        """The link's counters now."""
        with self._lock:
            c = self._counts
            _, vh, vg, vd = self._video_stats
            return LinkStats(
                at_packets=c["at_packets"], navdata_received=c["navdata_received"],
                navdata_malformed=c["navdata_malformed"], navdata_stale=c["navdata_stale"],
                navdata_bootstrap=c["navdata_bootstrap"], navdata_triggers=c["navdata_triggers"],
                configs_acked=c["configs_acked"], configs_failed=c["configs_failed"],
                video_connects=c["video_connects"], video_frames=c["video_frames"],
                video_dropped_headers=vh, video_garbage_bytes=vg, video_decode_errors=vd,
                video_waiting_idr=c["video_waiting_idr"], frames_superseded=c["frames_superseded"],
                last_error=self._last_error,
            )

    def description(self) -> dict[str, Any]:
        """The client's configuration, JSON-ready: link, delays, camera sizes, session ids and the
        configuration keys queued at start (what a raw record needs to be replayed)."""
        with self._lock:
            configs = [[p.key, p.value] for p in self._configs]
        return {"client": "ArDroneClient", "link": asdict(self.link), "navdata_delay_s": self._navdata_delay,
                "video_delay_s": self._video_delay, "color": self.link.color,
                "camera_sizes": [[w, h, cam.value] for (w, h), cam in self._camera_sizes.items()],
                "ids": asdict(self.ids), "configs": configs}

    @property
    def navdata_delay_s(self) -> float:
        """Delay (s) subtracted from a navdata packet's arrival to date its capture."""
        return self._navdata_delay

    @property
    def video_delay_s(self) -> float:
        """Delay (s) subtracted from a frame's arrival to date its exposure."""
        return self._video_delay

    @property
    def configs_pending(self) -> int:
        """Configuration keys not yet acknowledged (or given up)."""
        with self._lock:
            return len(self._configs)

    @property
    def last_state(self) -> StateBit:
        """State word of the newest navdata packet."""
        return self._last_state

    # -- AT sender -----------------------------------------------------------------------------------

    def _queue_config(self, key: str, value: str) -> None:
        with self._lock:
            for p in self._configs:
                if p.key == key and p.phase in ("clear", "send"):  # not on the wire yet: replace
                    p.value = value
                    return
            self._configs.append(_PendingConfig(key, value))

    def _config_step(self, enc: at.AtEncoder, now: float) -> list[str]:
        """The commands the configuration dance wants in this packet."""
        with self._lock:
            if not self._configs:
                return []
            if not math.isfinite(self._last_state_t):
                return []  # no navdata yet: an ACK could not be seen
            p = self._configs[0]
            ack = bool(self._last_state & StateBit.COMMAND_ACK)
            fresh = p.t_phase is not None and self._last_state_t > p.t_phase  # navdata newer than our last step
        if p.phase == "clear":  # an ACK still set from before: clear it before a new CONFIG
            if p.t_phase is None:
                p.t_phase = now
            if ack and now - p.t_phase <= self.link.ack_timeout_s:
                return [enc.ctrl(at.CTRL_ACK)]
            p.phase = "send"
        if p.phase == "send":
            p.phase, p.t_phase, p.attempts = "wait_ack", now, p.attempts + 1
            return [enc.config_ids(self.ids), enc.config(p.key, p.value)]
        if p.phase == "wait_ack":
            if ack and fresh:
                p.phase, p.t_phase = "ack", now
                with self._lock:
                    self._counts["configs_acked"] += 1
            elif now - p.t_phase > self.link.ack_timeout_s:
                if p.attempts > self.link.config_retries:
                    self._finish_config(p, failed=True)
                else:
                    p.phase = "send"
                return []
            else:
                return []
        if p.phase == "ack":
            if (not ack and fresh) or now - p.t_phase > self.link.ack_timeout_s:
                self._finish_config(p, failed=False)
                return []
            return [enc.ctrl(at.CTRL_ACK)]
        return []

    def _finish_config(self, p: _PendingConfig, *, failed: bool) -> None:
        with self._lock:
            if self._configs and self._configs[0] is p:
                self._configs.popleft()
            if failed:
                self._counts["configs_failed"] += 1
                self._last_error = f"no ACK for {p.key}={p.value} after {p.attempts} attempts"

    def _at_loop(self) -> None:
        enc = at.AtEncoder()
        dest = (self.link.host, self.link.at_port)
        while not self._stop.is_set():
            now = self._clock.now()
            with self._lock:
                command, takeoff = self._command, self._takeoff
                emergency = now < self._emergency_until
                watchdog = bool(self._last_state & StateBit.COM_WATCHDOG)
            cmds = [enc.ref(takeoff=takeoff, emergency=emergency), enc.pcmd(command)]
            if watchdog:
                cmds.append(enc.comwdg())
            cmds += self._config_step(enc, now)
            try:
                for packet in at.pack_commands(cmds):
                    self._at_sock.sendto(packet, dest)
                with self._lock:
                    self._counts["at_packets"] += 1
            except OSError as exc:
                with self._lock:
                    self._last_error = f"AT send: {exc}"
            self._stop.wait(self.link.at_period_s)

    # -- navdata receiver ----------------------------------------------------------------------------

    def _navdata_loop(self) -> None:
        dest = (self.link.host, self.link.navdata_port)
        parser = navdata.NavdataParser()
        last_seq = -1
        last_rx = -math.inf
        last_trigger = -math.inf
        while not self._stop.is_set():
            now = self._clock.now()
            if now - max(last_rx, last_trigger) > self.link.navdata_timeout_s:
                try:
                    self._nav_sock.sendto(navdata.NAVDATA_TRIGGER, dest)
                except OSError as exc:
                    with self._lock:
                        self._last_error = f"navdata trigger: {exc}"
                last_trigger = now
                if now - last_rx > self.link.navdata_timeout_s:
                    last_seq = -1  # after a silence the drone may have restarted its numbering
                with self._lock:
                    self._counts["navdata_triggers"] += 1
            try:
                data, _ = self._nav_sock.recvfrom(navdata.MAX_PACKET_BYTES + 1)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            t_received = self._clock.now()
            if self._recorder is not None:
                self._recorder.navdata(data, t_received)
            try:
                packet, sample = decode_navdata(parser, data, t_received=t_received, delay_s=self._navdata_delay)
            except ProtocolError as exc:
                with self._lock:
                    self._counts["navdata_malformed"] += 1
                    self._last_error = str(exc)
                continue
            last_rx = t_received
            if packet.seq <= last_seq:
                with self._lock:
                    self._counts["navdata_stale"] += 1
                continue
            last_seq = packet.seq
            with self._lock:
                self._last_state = packet.state
                self._last_state_t = t_received
                self._counts["navdata_received"] += 1
                if sample is not None:
                    self._navdata.append(sample)
                bootstrap = packet.bootstrap
                if bootstrap:
                    self._counts["navdata_bootstrap"] += 1
                    queued = any(p.key == "general:navdata_demo" for p in self._configs)
            if bootstrap and not queued:
                self._queue_config("general:navdata_demo", "TRUE" if self.link.navdata_demo else "FALSE")

    # -- video receiver --------------------------------------------------------------------------------

    def _video_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock = socket.create_connection((self.link.host, self.link.video_port),
                                                timeout=self.link.connect_timeout_s)
            except OSError as exc:
                with self._lock:
                    self._last_error = f"video connect: {exc}"
                self._stop.wait(self.link.connect_timeout_s)
                continue
            sock.settimeout(0.2)
            if self._recorder is not None:
                self._recorder.video_connect(self._clock.now())
            self._video_sock = sock
            with self._lock:
                self._counts["video_connects"] += 1
            self._receive_video(sock)
            self._video_sock = None
            sock.close()

    def _receive_video(self, sock: socket.socket) -> None:
        parser = video.PaveStreamParser()
        decoder = video.H264Decoder(color=self.link.color)
        base = self._video_stats
        while not self._stop.is_set():
            try:
                data = sock.recv(65536)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            if not data:
                return  # the drone closed the stream: reconnect
            t_received = self._clock.now()
            if self._recorder is not None:
                self._recorder.video(data, t_received)
            for pave in parser.feed(data):
                image = decoder.decode(pave)
                if image is None:
                    continue
                camera = self._camera_sizes.get((image.shape[1], image.shape[0]), self._camera)
                with self._lock:
                    if self._frame is not None:
                        self._counts["frames_superseded"] += 1
                    self._frame = Frame(t_capture=t_received - self._video_delay, t_received=t_received,
                                        camera=camera, seq=pave.header.frame_number, image=image)
                    self._counts["video_frames"] += 1
            with self._lock:
                self._counts["video_waiting_idr"] = decoder.skipped_waiting_idr
                self._video_stats = (base[0] + parser.frames, base[1] + parser.dropped_headers,
                                     base[2] + parser.garbage_bytes, base[3] + decoder.errors)
