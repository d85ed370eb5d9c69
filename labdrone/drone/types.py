"""Types the drone layer produces: navdata samples, camera frames, commands, visual poses.

Everything is SI and in the frames of DESIGN.md (``labdrone.geometry``): angles in rad with
the z-up convention (positive pitch = nose down, positive roll = right side down, positive yaw = turn
left), body velocities in FLU m/s, altitude in m. The AR.Drone's own units and signs (millidegrees,
mm, FRD angles) are converted in ``drone.ardrone2`` and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum, IntEnum, IntFlag

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FirmwareLimits",
    "CameraId",
    "ControlState",
    "StateBit",
    "NavdataSample",
    "Frame",
    "Command",
    "VisualPose",
]


class CameraId(Enum):
    """Which camera streams (the AR.Drone 2.0 streams one at a time: ``video:video_channel``)."""

    FRONT = "front"
    BOTTOM = "bottom"


class ControlState(IntEnum):
    """Major control state of the AR.Drone firmware (``ctrl_state >> 16``)."""

    DEFAULT = 0
    INIT = 1
    LANDED = 2
    FLYING = 3
    HOVERING = 4
    TEST = 5
    TAKING_OFF = 6
    GOTO_FIX = 7
    LANDING = 8
    LOOPING = 9

    @property
    def airborne(self) -> bool:
        """True while the drone is off the ground under its own control."""
        return self in (ControlState.FLYING, ControlState.HOVERING, ControlState.TAKING_OFF,
                        ControlState.GOTO_FIX, ControlState.LANDING, ControlState.LOOPING)


class StateBit(IntFlag):
    """Bits of the navdata header's state word (ARDroneLib ``config.h``)."""

    FLYING = 1 << 0
    VIDEO = 1 << 1
    VISION = 1 << 2
    CONTROL_ALGO = 1 << 3
    ALTITUDE_CONTROL = 1 << 4
    START_BUTTON = 1 << 5
    COMMAND_ACK = 1 << 6
    CAMERA_READY = 1 << 7
    TRAVELLING = 1 << 8
    USB = 1 << 9
    NAVDATA_DEMO = 1 << 10
    NAVDATA_BOOTSTRAP = 1 << 11
    MOTORS_PROBLEM = 1 << 12
    COM_LOST = 1 << 13
    SOFTWARE_FAULT = 1 << 14
    LOW_BATTERY = 1 << 15
    USER_EMERGENCY = 1 << 16
    TIMER_ELAPSED = 1 << 17
    MAGNETO_NEEDS_CALIB = 1 << 18
    ANGLES_OUT_OF_RANGE = 1 << 19
    TOO_MUCH_WIND = 1 << 20
    ULTRASOUND_DEAF = 1 << 21
    CUTOUT = 1 << 22
    PIC_VERSION_OK = 1 << 23
    ATCODEC_THREAD_ON = 1 << 24
    NAVDATA_THREAD_ON = 1 << 25
    VIDEO_THREAD_ON = 1 << 26
    ACQUISITION_THREAD_ON = 1 << 27
    CONTROL_WATCHDOG = 1 << 28
    ADC_WATCHDOG = 1 << 29
    COM_WATCHDOG = 1 << 30
    EMERGENCY = 1 << 31


@dataclass(frozen=True)
class NavdataSample:
    """One navdata packet, converted to SI and the z-up frames.

    Attributes
    ----------
    t_capture : float
        When the drone measured it, on the executive's clock (s). The real driver sets it to the
        arrival time minus the modelled navdata delay; the simulator knows it exactly.
    t_received : float
        When the executive received it (s, same clock).
    seq : int
        Navdata sequence number (packets with a sequence <= the last one are dropped upstream).
    state : StateBit
        Header state word.
    control_state : ControlState
        Major control state.
    battery : float
        Remaining charge, fraction in [0, 1].
    roll, pitch, yaw : float
        Attitude (rad). Yaw drifts and has an arbitrary origin: use it as increments.
    altitude : float
        Ultrasound range to whatever is below (m); reads the floor, a table, a step...
    vx, vy, vz : float
        Body-frame FLU velocities from the bottom camera's optical flow (m/s); ``vz`` as sent.
    ax, ay, az : float
        Body-frame specific force from the accelerometer (m/s^2; about +9.81 on az at rest).
    """

    t_capture: float
    t_received: float
    seq: int
    state: StateBit
    control_state: ControlState
    battery: float
    roll: float
    pitch: float
    yaw: float
    altitude: float
    vx: float
    vy: float
    vz: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    az: float = 9.81

    @property
    def flying(self) -> bool:
        return bool(self.state & StateBit.FLYING)

    @property
    def emergency(self) -> bool:
        return bool(self.state & StateBit.EMERGENCY)

    @property
    def low_battery(self) -> bool:
        return bool(self.state & StateBit.LOW_BATTERY)


@dataclass(frozen=True, eq=False)
class Frame:
    """One decoded camera image.

    Attributes
    ----------
    t_capture : float
        Exposure time on the executive's clock (s) (arrival minus modelled video delay on the real
        drone).
    t_received : float
        Arrival time (s).
    camera : CameraId
        Which camera took it.
    seq : int
        Frame number, increasing.
    image : ndarray
        uint8, (H, W) grayscale or (H, W, 3) BGR; the simulator renders grayscale.
    """

    t_capture: float
    t_received: float
    camera: CameraId
    seq: int
    image: NDArray[np.uint8] = field(repr=False)

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])


def _check_unit(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or abs(v) > 1.0:
        raise ValueError(f"Command.{name} must be a finite number in [-1, 1]; got {value!r}")
    return v


@dataclass(frozen=True)
class Command:
    """A normalised flight command (the AR.Drone's PCMD), in the z-up conventions.

    ``roll`` and ``pitch`` are fractions of ``control:euler_angle_max`` (positive pitch = nose down =
    accelerate forward, positive roll = right side down = accelerate to -y); ``gaz`` a fraction of
    ``control:control_vz_max`` (positive up); ``yaw`` a fraction of ``control:control_yaw``
    (positive = turn left). ``hover=True`` asks the firmware to hold position itself (PCMD flag 0)
    and ignores the four values. The driver maps to PCMD: roll kept, pitch and yaw negated.
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    hover: bool = False

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "gaz", "yaw"):
            object.__setattr__(self, name, _check_unit(name, getattr(self, name)))

    @classmethod
    def hover_command(cls) -> "Command":
        return cls(hover=True)


@dataclass(frozen=True, eq=False)
class VisualPose:
    """A pose from a world localisation source (SLAM), in that source's map frame, up to scale.

    Attributes
    ----------
    t_capture : float
        Capture time of the image it came from (s).
    position_map : ndarray (3,)
        Camera centre in the map frame (map units: metres times an unknown scale).
    camera_to_map : ndarray (3, 3)
        Rotation of the camera axes (OpenCV convention) in the map frame.
    tracking : bool
        False while the source has lost tracking (the pose fields are then the last good ones).
    quality : float
        In [0, 1], the source's own confidence.
    source : str
        Which localiser produced it (e.g. "sim_slam_sensor", "marker_board").
    map_id : int
        Which map the pose is in; it changes when the source re-initialises (a new map has a new,
        unknown scale and origin: the map-scale estimate must start again).
    """

    t_capture: float
    position_map: NDArray[np.float64]
    camera_to_map: NDArray[np.float64]
    tracking: bool
    quality: float
    source: str
    map_id: int = 0


@dataclass(frozen=True)
class FirmwareLimits:
    """The AR.Drone's scaling of normalised PCMD values (``control:*`` config keys).

    Defaults are the ones ardrone_autonomy's sample launch file sets (reference/ardrone2-protocol.md).
    """

    euler_angle_max: float = 0.21  # rad, roll/pitch at |u| = 1
    control_vz_max: float = 0.7  # m/s, climb rate at |u_gaz| = 1 (700 mm/s)
    control_yaw: float = 1.75  # rad/s, yaw rate at |u_yaw| = 1

    def check(self) -> FirmwareLimits:
        """``self`` if every limit is a finite positive number, else ValueError naming it."""
        for name in ("euler_angle_max", "control_vz_max", "control_yaw"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"FirmwareLimits.{name} must be a finite number > 0; got {value!r}")
        if self.euler_angle_max >= math.pi / 2:
            raise ValueError("FirmwareLimits.euler_angle_max is in rad and must be < pi/2; "
                             f"got {self.euler_angle_max!r}")
        return self
