"""`SimDrone`: the simulated AR.Drone 2.0 behind the `Drone` interface, stepped by a simulated clock.

One step is ``STEP_S`` (5 ms, the firmware's 200 Hz sensor loop). Samples keep their own clocks,
counted from their start (never summed): navdata goes out every n-th step (``rate_hz`` = 200 / n
Hz, anything else is refused), frames at exactly ``k / rate_hz`` after the stream started, with the
camera pose interpolated within the step (`interpolate_state`), so a 60 fps camera gives 16.67 ms
spacing, not a 15/20 ms mix of the step grid. Each step:

1. the command link transmits the current PCMD (the driver repeats it at 30 Hz, as the real
   client does) and delivers what has arrived (delay, jitter, loss, scheduled outages);
2. scheduled kicks hit, the wind gust evolves;
3. the firmware turns the command into set-points, the plant integrates, collisions/touchdowns
   feed back into the firmware state machine, the battery drains;
4. the navdata model measures; every n-th step a packet goes on the navdata link;
5. the streaming camera takes the frames whose capture times fall in the step (a `FrameTicket`,
   developed only if fetched);
   the frames that reach the ground station feed the SLAM sensor model, whose poses arrive after
   ``SLAM_PROCESSING_S``;
6. the ground truth is recorded.

Everything random comes from one seed split into independent streams, so a flight is
reproducible, and a change in one consumer (say, which frames are fetched) changes nothing else.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Command, ControlState, Frame, NavdataSample, StateBit, VisualPose
from labdrone.geometry import concat
from labdrone.lab import LabConfig

from .camera import CameraPipeline, FrameTicket
from .config import PHYSICS_STEP_S, SimConfig, check_navdata_rate, navdata_period_steps
from .dynamics import Plant, PlantState, interpolate_state
from .firmware import Firmware
from .link import DelayLine
from .navdata import NavdataModel, NavdataReading
from .render import Renderer
from .slam_sensor import SimSlamSensor
from .truth import GroundTruth
from .world import Scene

__all__ = ["STEP_S", "PCMD_PERIOD_S", "SLAM_PROCESSING_S", "MAX_STEP_TO_S", "SimDrone", "check_step_time"]

STEP_S = PHYSICS_STEP_S
MAX_STEP_TO_S = 600.0  # the longest span one step_to call may advance (s): a runaway clock is refused
PCMD_PERIOD_S = 1.0 / 30.0  # the driver's AT*PCMD repeat period
SLAM_PROCESSING_S = 0.02  # PTAM-like tracking time per frame on the ground station
_THUMBNAIL_SCALE = 0.2  # front-view thumbnail the SLAM sensor model judges texture on
_CAMERA_SWITCH_S = 0.1  # encoder restart after video:video_channel changes
_SLAM_VIEW_EVERY = 3  # front frames between two judgements of the view's texture (10 Hz at 30 fps)


def check_step_time(t: float, *, now: float, max_span_s: float = MAX_STEP_TO_S) -> float:
    """``t`` as a float if `SimDrone.step_to` may advance to it from ``now`` (s), else raise.

    Refused: a non-number (TypeError), NaN or an infinity, a time before ``now``, and a span
    longer than ``max_span_s`` (a caller flying a long simulation calls step_to repeatedly; one
    call asking for hours is a clock bug, and looping on it would hang the process).
    """
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)):
        raise TypeError(f"SimDrone.step_to: t must be a number of seconds; got {type(t).__name__} {t!r}")
    v = float(t)
    if not math.isfinite(v):
        raise ValueError(f"SimDrone.step_to: t must be a finite time (s); got {t!r}")
    if v < now - 1e-9:
        raise ValueError(f"SimDrone.step_to: time must not decrease; at {now:.6f} s, asked {v:.6f} s")
    if v - now > max_span_s:
        raise ValueError(
            f"SimDrone.step_to: expected an advance of at most {max_span_s:g} s per call (call it repeatedly "
            f"for longer spans); at {now:.6f} s, asked t = {v!r} ({v - now:.3f} s ahead)"
        )
    return v


class SimDrone:
    """A simulated AR.Drone 2.0 implementing `labdrone.drone.interface.SteppedDrone`.

    Parameters
    ----------
    lab : LabConfig
        The lab (room, cameras, firmware limits, ``[sim]`` section).
    seed : int, optional
        Overrides ``lab.sim.seed``.
    renderer : Renderer, optional
        Share a renderer (and its scene) between drones or with tests.
    t0 : float
        Simulated clock at the start (s).

    Attributes
    ----------
    truth : GroundTruth
        The record of what really happened. For tests and the flight record only: the executive's
        mission record reads it; behaviours are never handed it (they see the `Drone` interface).
    """

    def __init__(self, lab: LabConfig, *, seed: int | None = None, renderer: Renderer | None = None,
                 t0: float = 0.0) -> None:
        if lab.sim is None:  # a LabConfig built in code without a [sim] section
            lab = replace(lab, sim=SimConfig())
        self.lab = lab
        sim = lab.sim
        check_navdata_rate(sim.navdata.rate_hz)  # a SimConfig built in code skips the parser's check
        self._nav_every = navdata_period_steps(sim.navdata.rate_hz)
        self.seed = sim.seed if seed is None else int(seed)
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(9)]
        (rng_wind, rng_nav, rng_navlink, rng_cmdlink, rng_vidlink, rng_front, rng_bottom, rng_slam,
         rng_poselink) = streams
        self.renderer = renderer if renderer is not None else Renderer(lab)
        self.scene: Scene = self.renderer.scene
        home = lab.home
        start = np.array([home.position_m[0], home.position_m[1], 0.0])
        self.plant = Plant(sim.dynamics, ground_height=self.scene.ground_height, obstacle=self.scene.inside_obstacle,
                           edge_support=self.scene.edge_support, position=start, yaw=math.radians(home.yaw_deg),
                           t=t0)
        self.firmware = Firmware(sim.dynamics, lab.firmware, sim.battery, sim.command)
        self.navdata_model = NavdataModel(sim.navdata, rng_nav, ground_contrast=self.scene.ground_contrast,
                                          ground_height=self.scene.ground_height,
                                          surface_heights=tuple(b.height_m for b in lab.benches),
                                          drag_per_s=sim.dynamics.drag_linear_per_s)
        self._nav_link: DelayLine[NavdataSample] = DelayLine(
            delay_s=sim.navdata.delay_s, jitter_s=sim.navdata.jitter_s, loss=sim.navdata.loss, rng=rng_navlink,
            ordered=True)  # one Wi-Fi hop: jitter bunches packets up, it hardly reorders them
        self._cmd_link: DelayLine[tuple[str, object]] = DelayLine(
            delay_s=sim.command.delay_s, jitter_s=sim.command.jitter_s, loss=sim.command.loss, rng=rng_cmdlink,
            ordered=True)
        self._video_link: DelayLine[FrameTicket] = DelayLine(
            delay_s=sim.video.delay_s, jitter_s=sim.video.jitter_s, loss=sim.video.drop_probability, rng=rng_vidlink,
            ordered=True)
        self._pose_link: DelayLine[VisualPose] = DelayLine(delay_s=SLAM_PROCESSING_S, jitter_s=0.0, loss=0.0,
                                                           rng=rng_poselink, ordered=True)
        self._pipelines = {
            CameraId.FRONT: CameraPipeline(lab.front_camera, sim.video, self.renderer, rng_front),
            CameraId.BOTTOM: CameraPipeline(lab.bottom_camera, sim.video, self.renderer, rng_bottom),
        }
        self.slam = SimSlamSensor(sim.slam, rng_slam)
        self._rng_wind = rng_wind
        self.truth = GroundTruth()
        self.truth.slam_maps = self.slam.maps

        self._t0 = t0
        self._steps = 0
        self._t = t0  # simulated time reached, t0 + steps * STEP_S
        self._now = t0  # the caller's clock (step_to's argument): what has arrived by then is handed over
        self._command = Command.hover_command()
        self._next_pcmd_t = t0
        self._nav_seq = 0
        self._last_nav_seq_out = 0
        self._streaming = CameraId.FRONT
        self._frame_t0 = t0  # the streaming camera's clock: frame k at _frame_t0 + k / rate_hz
        self._frame_k = 0
        self._gust = np.zeros(2)
        self._kicks = list(sim.kicks)
        self._closed = False
        self._newest_ticket: FrameTicket | None = None
        self._slam_frames = 0
        self._slam_thumbnail = None
        self._slam_planar_share = 0.0
        self.truth.record_state(self.plant.state, self.firmware.control_state, self.firmware.battery)

    # -- the Drone interface -------------------------------------------------------------------

    @property
    def camera(self) -> CameraId:
        """The camera the drone streams now (a switch takes effect after the command delay)."""
        return self._streaming

    @property
    def t(self) -> float:
        """The simulated time reached (s): the last step at or before the latest `step_to` time."""
        return self._t

    def takeoff(self) -> None:
        self._send_ref("takeoff")

    def land(self) -> None:
        self._send_ref("land")

    def emergency(self) -> None:
        self._send_ref("emergency")

    def reset_emergency(self) -> None:
        """Clear an emergency once on the ground (the AT*REF emergency toggle). Not in the Drone
        interface: the executive never needs it in flight."""
        self._send_ref("reset_emergency")

    def send(self, command: Command) -> None:
        """The driver repeats ``command`` every `PCMD_PERIOD_S` until the next one."""
        if not isinstance(command, Command):
            raise TypeError(f"SimDrone.send: expected a labdrone.drone.types.Command; got {type(command).__name__}")
        self._command = command

    def select_camera(self, camera: CameraId) -> None:
        if not isinstance(camera, CameraId):
            raise TypeError(f"SimDrone.select_camera: expected a CameraId; got {camera!r}")
        self._send_ref("camera", camera)

    def poll_navdata(self) -> list[NavdataSample]:
        """Navdata arrived since the last call, oldest first; stale sequence numbers dropped (as
        the real driver does with reordered UDP packets)."""
        out = []
        for _, sample in self._nav_link.pop_until(self._now):
            if sample.seq > self._last_nav_seq_out:
                self._last_nav_seq_out = sample.seq
                out.append(sample)
        return out

    def latest_frame(self) -> Frame | None:
        """The newest frame arrived since the last call (rendered now), or None."""
        self._drain_video()
        ticket, self._newest_ticket = self._newest_ticket, None
        if ticket is None:
            return None
        return self._pipelines[ticket.camera].develop(ticket)

    @property
    def has_world_source(self) -> bool:
        """Whether the SLAM sensor model runs (``[sim.slam] enabled``); without it
        `poll_visual_poses` never delivers anything, as the real drone has no world source."""
        return self.lab.sim.slam.enabled

    def poll_visual_poses(self) -> list[VisualPose]:
        """Poses of the SLAM sensor model that arrived since the last call, oldest first (none
        when the sensor is disabled)."""
        self._drain_video()
        return [p for _, p in self._pose_link.pop_until(self._now)]

    def close(self) -> None:
        """Stop the links; the drone, no longer commanded, will hover then land (com watchdog)."""
        self._closed = True

    def step_to(self, t: float) -> None:
        """Advance the simulated world to ``t`` (s), in steps of `STEP_S`.

        Raises
        ------
        TypeError, ValueError
            ``t`` is not a number, not finite, earlier than the last call, or more than
            `MAX_STEP_TO_S` ahead of it (`check_step_time`).
        """
        t = check_step_time(t, now=self._now)
        n = math.floor((t + 1e-9 - self._t0) / STEP_S) - self._steps  # counted: no summed drift
        for _ in range(max(0, n)):
            self._step()
        self._now = max(self._now, t)

    # -- internals -----------------------------------------------------------------------------

    def _outage_end(self, t: float) -> float | None:
        for o in self.lab.sim.command.outages:
            if o.t_s <= t < o.t_s + o.duration_s:
                return o.t_s + o.duration_s
        return None

    def _send_ref(self, kind: str, arg: object = None) -> None:
        if self._closed:
            return
        # the client repeats AT*REF until the drone reacts: it arrives, after an outage if need be
        t = self._now
        end = self._outage_end(t)
        self._cmd_link.send(end if end is not None else t, (kind, arg), lossless=True)

    def _drain_video(self) -> None:
        for _, ticket in self._video_link.pop_until(self._now):
            self._newest_ticket = ticket

    def _apply(self, t: float, kind: str, arg: object) -> None:
        fw = self.firmware
        before = fw.control_state
        if kind == "pcmd":
            fw.on_pcmd(arg, t)  # type: ignore[arg-type]
            self.truth.record_command(t, arg)  # type: ignore[arg-type]
        elif kind == "takeoff":
            fw.on_takeoff(t)
        elif kind == "land":
            fw.on_land(t)
        elif kind == "emergency":
            fw.on_emergency(t)
            self.truth.record_event(t, "emergency", "user")
        elif kind == "reset_emergency":
            fw.reset_emergency()
        elif kind == "camera":
            if arg != self._streaming:
                self._streaming = arg  # type: ignore[assignment]
                self._frame_t0, self._frame_k = t + _CAMERA_SWITCH_S, 0
                self.truth.record_event(t, "camera", arg.value)  # type: ignore[union-attr]
        if fw.control_state != before:
            self.truth.record_event(t, "state", fw.control_state.name)

    def _step(self) -> None:
        t1 = self._t0 + (self._steps + 1) * STEP_S  # counted, not summed: no drift over long flights
        sim = self.lab.sim
        fw = self.firmware

        # 1. command link
        while self._next_pcmd_t <= t1 + 1e-12:
            tx = self._next_pcmd_t
            self._next_pcmd_t += PCMD_PERIOD_S
            if not self._closed and self._outage_end(tx) is None:
                self._cmd_link.send(tx, ("pcmd", self._command))
        for arrival, (kind, arg) in self._cmd_link.pop_until(t1):
            self._apply(arrival, kind, arg)

        # 2. disturbances
        while self._kicks and self._kicks[0].t_s <= t1:
            k = self._kicks.pop(0)
            if k.kind == "push":
                self.plant.push(k.axis, k.delta, k.duration_s)
                blocked = None
            else:
                blocked = self.plant.kick(k.axis, k.delta, kind=k.kind)
            detail = f"{k.axis} {k.delta:+g} {k.unit}" + {"velocity": "", "displacement": " displacement",
                                                           "push": f" push over {k.duration_s:g} s"}[k.kind]
            self.truth.record_event(k.t_s, "kick", detail + (f" (blocked by {blocked})" if blocked else ""))
        w = sim.wind
        a = math.exp(-STEP_S / w.gust_time_constant_s)
        self._gust = a * self._gust + math.sqrt(1.0 - a * a) * w.gust_std_m_s * self._rng_wind.standard_normal(2)
        wind = np.array(w.mean_m_s) + self._gust

        # 3. firmware and plant
        state_before = fw.control_state
        plant_before = self.plant.state
        u = fw.setpoints(t1, clearance=self.plant.ground_clearance(),
                         velocity_estimate=self.navdata_model.velocity_belief)
        result = self.plant.step(STEP_S, u, wind)
        fw.after_step(t1, STEP_S, result, clearance=self.plant.ground_clearance())
        if result.collision is not None and not any(
                e.kind == "collision" and t1 - e.t < 0.5 for e in self.truth.events[-5:]):
            self.truth.record_event(t1, "collision", result.collision)
        if fw.control_state != state_before:
            self.truth.record_event(t1, "state", fw.control_state.name + (f" ({fw.last_event})" if fw.last_event else ""))
        state = self.plant.state
        self._t = t1
        self._steps += 1

        # 4. navdata
        landed = fw.control_state == ControlState.LANDED and not fw.falling
        reading = self.navdata_model.measure(state, dt=STEP_S, landed=landed)
        if (self._steps - 1) % self._nav_every == 0:  # every n-th sample of the 200 Hz loop
            self._nav_seq += 1
            bits = fw.state_bits(t1, vision=reading.vision, ultrasound_ok=reading.ultrasound_ok)
            self._emit_navdata(t1, reading, bits)

        # 5. cameras and the SLAM sensor model: the frames whose capture times fall in this step
        rate = self._pipelines[self._streaming].camera.rate_hz
        while (t_frame := self._frame_t0 + self._frame_k / rate) <= t1 + 1e-9:
            self._frame_k += 1
            if t_frame >= plant_before.t - 1e-9:
                self._take_frame(t_frame, interpolate_state(plant_before, state, t_frame))

        # 6. truth
        self.truth.record_state(state, fw.control_state, fw.battery)

    def _emit_navdata(self, t: float, r: NavdataReading, bits: StateBit) -> None:
        fw = self.firmware
        arrival = self._nav_link.schedule(t)
        sample = NavdataSample(
            t_capture=t, t_received=t if arrival is None else arrival, seq=self._nav_seq, state=bits,
            control_state=fw.control_state, battery=fw.battery, roll=r.roll, pitch=r.pitch, yaw=r.yaw,
            altitude=r.altitude, vx=r.vx, vy=r.vy, vz=r.vz, ax=r.ax, ay=r.ay, az=r.az,
        )
        self.truth.record_navdata(sample, arrival is not None)
        if arrival is not None:
            self._nav_link.push(arrival, sample)

    def _take_frame(self, t: float, state: PlantState) -> None:
        cam = self._streaming
        pipe = self._pipelines[cam]
        camera_to_world = concat(pipe.camera.camera_to_body, state.body_to_world_transform)
        omega_body = self._body_rates(state)
        arrival = self._video_link.schedule(t)  # None: the frame is dropped
        ticket = pipe.take(t, t if arrival is None else arrival, camera_to_world, omega_body,
                           pipe.camera.camera_to_body)
        self.truth.record_frame(t, arrival, cam, ticket.seq, camera_to_world)
        if arrival is None:
            return
        self._video_link.push(arrival, ticket)
        if not self.lab.sim.slam.enabled:
            return
        if cam == CameraId.FRONT:
            # the view's texture is judged on every few frames (it changes slowly); the pose on all
            self._slam_frames += 1
            if self._slam_thumbnail is None or self._slam_frames % _SLAM_VIEW_EVERY == 0:
                self._slam_thumbnail = self.renderer.render("front", camera_to_world, t=t, scale=_THUMBNAIL_SCALE)
                self._slam_planar_share = self._instrument_share(camera_to_world, t)
            pose = self.slam.observe(t, camera_to_world, yaw_rate=state.yaw_rate, thumbnail=self._slam_thumbnail,
                                     planar_share=self._slam_planar_share)
            pose_arrival = arrival + SLAM_PROCESSING_S
            self.truth.record_visual_pose(pose, pose_arrival)
            self._pose_link.push(pose_arrival, pose)
            if len(self.slam.maps) != len(self.truth.events_of("slam_map")) + 1:
                self.truth.record_event(t, "slam_map", f"map {self.slam.map.map_id} scale {self.slam.map.scale:.3f}")
        else:
            self._slam_thumbnail = None
            self.slam.observe(t, camera_to_world, yaw_rate=state.yaw_rate, thumbnail=None)

    def _instrument_share(self, camera_to_world: NDArray[np.float64], t: float) -> float:
        """Share (0..1) of the front image covered by the instrument panels the camera faces
        (the SLAM model's planar degradation); 0 unless the model is switched on."""
        cfg = self.lab.sim.slam
        if cfg.planar_onset_share >= 1.0:
            return 0.0
        cam = np.asarray(camera_to_world, dtype=float)[:3, 3]
        share = 0.0
        for inst in self.lab.instruments:
            panel = inst.plane_to_world(t)
            if float(np.dot(cam - panel[:3, 3], -panel[:3, 2])) > 0.0:  # in front (frame z points into it)
                share += self.renderer.visible_fraction(inst.name, "front", camera_to_world, t=t)
        return min(share, 1.0)

    @staticmethod
    def _body_rates(state: PlantState) -> NDArray[np.float64]:
        """Body angular velocity (3,) (rad/s) from the Euler rates (z-y'-x'' kinematics)."""
        sr, cr = math.sin(state.roll), math.cos(state.roll)
        sp, cp = math.sin(state.pitch), math.cos(state.pitch)
        dr, dp, dy = state.roll_rate, state.pitch_rate, state.yaw_rate
        return np.array([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp])
