"""The AR.Drone's on-board software as the simulator sees it: control state machine, PCMD scaling,
the hover velocity hold, take-off/landing sequences, com watchdog, battery and emergency.

States follow ``ctrl_state`` of the real firmware (reference/ardrone2-protocol.md): LANDED,
TAKING_OFF, HOVERING (PCMD hover flag), FLYING (progressive PCMD), LANDING; an emergency cuts the
motors from any state, the body falls and ends LANDED with the EMERGENCY bit set until
`Firmware.reset_emergency`. The com watchdog: no command for ``watchdog_s`` sets COM_WATCHDOG (a
single lost 30 Hz packet can flicker it, as on the real drone); after ``hover_after_s`` the drone
stops obeying the last PCMD and hovers; after ``lost_s`` it sets COM_LOST and lands.

PCMD gaz maps to a climb-rate set-point ``gaz * control_vz_max``, times ``descent_gain`` (1.7 by
default, tum's model says 2) when descending: the real drone sinks faster than it climbs.

What it does not model: the firmware's ultrasound altitude hold (gaz = 0 holds the climb rate at
zero, it does not follow the floor), flips, magnetometer modes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import Command, ControlState, StateBit
from labdrone.drone.types import FirmwareLimits

from .config import BatteryConfig, CommandLinkConfig, DynamicsConfig
from .dynamics import GRAVITY, PlantInput, StepResult

__all__ = ["Firmware"]

_ALWAYS_ON = (StateBit.NAVDATA_THREAD_ON | StateBit.VIDEO_THREAD_ON | StateBit.ACQUISITION_THREAD_ON
              | StateBit.ATCODEC_THREAD_ON | StateBit.PIC_VERSION_OK | StateBit.CAMERA_READY
              | StateBit.CONTROL_ALGO | StateBit.ALTITUDE_CONTROL | StateBit.VIDEO)
_MIN_TAKEOFF_BATTERY = 0.05  # fraction; the firmware refuses to take off below this


class Firmware:
    """State machine and set-point generation of the simulated drone's own software.

    Parameters
    ----------
    dynamics : DynamicsConfig
        Take-off altitude, climb/descent speeds, crash speed, hover brake.
    limits : FirmwareLimits
        PCMD scaling (``control:euler_angle_max`` etc.).
    battery : BatteryConfig
    link : CommandLinkConfig
        Watchdog timings.
    """

    def __init__(self, dynamics: DynamicsConfig, limits: FirmwareLimits, battery: BatteryConfig,
                 link: CommandLinkConfig) -> None:
        self.dyn = dynamics
        self.limits = limits
        self.battery_config = battery
        self.link = link
        self.control_state = ControlState.LANDED
        self.emergency = False
        self.user_emergency = False
        self.com_lost = False
        self.battery = battery.initial_fraction
        self.command = Command.hover_command()
        self.last_command_t = 0.0
        self.last_event = ""
        self._falling = False

    # -- AT*REF / AT*PCMD as they arrive at the drone ------------------------------------------

    def on_takeoff(self, t: float) -> None:
        """AT*REF take-off bit received."""
        self.last_command_t = t
        if self.emergency or self.control_state != ControlState.LANDED:
            return
        if self.battery < _MIN_TAKEOFF_BATTERY:
            self.last_event = "takeoff refused: battery empty"
            return
        self.com_lost = False
        self.control_state = ControlState.TAKING_OFF

    def on_land(self, t: float) -> None:
        """AT*REF land received."""
        self.last_command_t = t
        if self.control_state in (ControlState.TAKING_OFF, ControlState.FLYING, ControlState.HOVERING):
            self.control_state = ControlState.LANDING

    def on_emergency(self, t: float) -> None:
        """AT*REF emergency bit received: motors off now."""
        self.last_command_t = t
        self.trigger_emergency("user emergency", user=True)

    def on_pcmd(self, command: Command, t: float) -> None:
        """AT*PCMD received."""
        self.command = command
        self.last_command_t = t
        if self.control_state == ControlState.HOVERING and not command.hover:
            self.control_state = ControlState.FLYING
        elif self.control_state == ControlState.FLYING and command.hover:
            self.control_state = ControlState.HOVERING

    def trigger_emergency(self, reason: str, *, user: bool = False) -> None:
        """Cut the motors (collision, crash, user request); an airborne body then falls."""
        if self.motors_on:
            self._falling = True
        self.emergency = True
        self.user_emergency = self.user_emergency or user
        self.last_event = reason

    def reset_emergency(self) -> None:
        """Clear the emergency once on the ground (AT*REF emergency toggle on the real drone)."""
        if self.control_state == ControlState.LANDED and not self._falling:
            self.emergency = False
            self.user_emergency = False

    @property
    def motors_on(self) -> bool:
        return (not self.emergency) and self.control_state in (
            ControlState.TAKING_OFF, ControlState.FLYING, ControlState.HOVERING, ControlState.LANDING)

    @property
    def falling(self) -> bool:
        """Motors cut while airborne (emergency): the body falls to the surface below."""
        return self._falling

    # -- every simulation step -----------------------------------------------------------------

    def setpoints(self, t: float, *, clearance: float, velocity_estimate: NDArray[np.float64]) -> PlantInput:
        """The inner loops' set-points now.

        ``clearance`` is the height above the surface below (m, truth: the firmware's own
        altitude is good enough for its sequences); ``velocity_estimate`` (2,) is the firmware's
        horizontal velocity in the heading frame (m/s, x forward, y left) from its optical flow,
        errors included: the hover hold brakes what it *believes* is the velocity.
        """
        if self.emergency:
            return PlantInput(motors=False, on_ground=not self._falling)
        cs = self.control_state
        if cs == ControlState.LANDED:
            return PlantInput(motors=False, on_ground=True)
        silent = t - self.last_command_t
        if cs in (ControlState.FLYING, ControlState.HOVERING):
            if silent > self.link.lost_s and not self.com_lost:
                self.com_lost = True
                self.control_state = cs = ControlState.LANDING
                self.last_event = "com lost: landing"
        if cs == ControlState.TAKING_OFF:
            remaining = self.dyn.takeoff_altitude_m - clearance
            if remaining <= 0.02:
                self.control_state = ControlState.HOVERING
            # climb, tapering over the last 0.3 m so the climb loop does not overshoot
            vz = self.dyn.takeoff_climb_m_s * min(1.0, max(remaining, 0.0) / 0.3 + 0.05)
            return self._hold(velocity_estimate, vz=vz)
        if cs == ControlState.LANDING:
            return self._hold(velocity_estimate, vz=-self.dyn.landing_descent_m_s)
        if self.battery <= 0.0:
            self.control_state = ControlState.LANDING
            self.last_event = "battery empty: landing"
            return self._hold(velocity_estimate, vz=-self.dyn.landing_descent_m_s)
        cmd = self.command
        if cmd.hover or silent > self.link.hover_after_s:
            return self._hold(velocity_estimate, vz=0.0)
        lim = self.limits
        roll, pitch = cmd.roll * lim.euler_angle_max, cmd.pitch * lim.euler_angle_max
        tilt = math.hypot(roll, pitch)
        if tilt > lim.euler_angle_max:  # the firmware saturates the combined tilt, not each axis
            roll, pitch = roll * lim.euler_angle_max / tilt, pitch * lim.euler_angle_max / tilt
        # the firmware descends faster than it climbs for the same |gaz| (DynamicsConfig.descent_gain)
        vz = cmd.gaz * lim.control_vz_max * (self.dyn.descent_gain if cmd.gaz < 0.0 else 1.0)
        return PlantInput(roll=roll, pitch=pitch, vz=vz,
                          yaw_rate=cmd.yaw * lim.control_yaw, motors=True, on_ground=False)

    def _hold(self, velocity_estimate: NDArray[np.float64], *, vz: float) -> PlantInput:
        """Brake the believed horizontal velocity to zero: a = -v / tau, tilt = atan(a / g)."""
        tau = self.dyn.hover_brake_time_constant_s
        ax, ay = -velocity_estimate[0] / tau, -velocity_estimate[1] / tau
        lim = self.limits.euler_angle_max
        pitch = float(np.clip(math.atan2(ax, GRAVITY), -lim, lim))  # nose down accelerates +x
        roll = float(np.clip(-math.atan2(ay, GRAVITY), -lim, lim))  # right side down accelerates -y
        return PlantInput(roll=roll, pitch=pitch, vz=vz, yaw_rate=0.0, motors=True, on_ground=False)

    def after_step(self, t: float, dt: float, result: StepResult, *, clearance: float) -> None:
        """Account for what the step did: collisions, touchdown, battery drain."""
        if result.collision is not None and self.motors_on:
            self.trigger_emergency(f"collision with {result.collision}")
        if result.touchdown_speed is not None or (clearance <= 1e-3 and self._falling):
            if self._falling:
                self._falling = False
                self.control_state = ControlState.LANDED
            elif self.control_state == ControlState.LANDING:
                self.control_state = ControlState.LANDED
            elif self.motors_on and self.control_state != ControlState.TAKING_OFF:
                speed = result.touchdown_speed or 0.0
                if speed > self.dyn.crash_vz_m_s:
                    self.trigger_emergency(f"crash on the floor at {speed:.2f} m/s")
                    self._falling = False
                    self.control_state = ControlState.LANDED
                else:
                    self.control_state = ControlState.LANDED
                    self.last_event = "touched down"
        if self.motors_on:
            self.battery = max(0.0, self.battery - dt / self.battery_config.flight_time_s)

    def state_bits(self, t: float, *, vision: bool, ultrasound_ok: bool) -> StateBit:
        """The navdata header state word now."""
        bits = _ALWAYS_ON
        if self.control_state.airborne and self.motors_on:
            bits |= StateBit.FLYING
        if vision:
            bits |= StateBit.VISION
        if self.emergency:
            bits |= StateBit.EMERGENCY
        if self.user_emergency:
            bits |= StateBit.USER_EMERGENCY
        if self.battery < self.battery_config.low_fraction:
            bits |= StateBit.LOW_BATTERY
        if t - self.last_command_t > self.link.watchdog_s:
            bits |= StateBit.COM_WATCHDOG
        if self.com_lost:
            bits |= StateBit.COM_LOST
        if not ultrasound_ok:
            bits |= StateBit.ULTRASOUND_DEAF
        return StateBit(bits)
