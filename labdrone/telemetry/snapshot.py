"""What the executive hands the MAVLink bridge once per tick: a frozen picture of the vehicle.

The bridge never reads the tree, the estimator or the drone directly; the executive builds a
`VehicleSnapshot` from them each tick and calls ``MavlinkBridge.publish(snapshot)``. Stage ids are
the MAVLink ``custom_mode`` (`DEFAULT_STAGES` is the map documented in ``docs/mavlink.md`` and
installed for MAVProxy by `custom_mode_map`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from labdrone.estimation.state import StateEstimate

__all__ = [
    "DEFAULT_STAGES",
    "STANDARD_MODES",
    "Stage",
    "LandedState",
    "Health",
    "LabOrigin",
    "VehicleSnapshot",
    "custom_mode_map",
    "install_custom_mode_map",
    "check_stage_map",
]

# custom_mode -> stage name. 1..6 are the six stages of thesis §3.8.2 in order; 7 is the teacher
# call of §4.7; 8/9 are the failsafe return and the motor cut.
DEFAULT_STAGES: Mapping[int, str] = MappingProxyType(
    {
        0: "IDLE",
        1: "INITIALISE",
        2: "DETECT",
        3: "INSPECT",
        4: "GO_HOME",
        5: "FIND_PAD",
        6: "LAND",
        7: "TEACHER_CALL",
        8: "FAILSAFE",
        9: "EMERGENCY",
    }
)


# Stages that are MAVLink standard modes (MAV_STANDARD_MODE), by stage name: a ground station that
# knows the standard-modes protocol offers its own "return" and "land" for them.
STANDARD_MODES: Mapping[str, int] = MappingProxyType({"GO_HOME": 5, "LAND": 7})  # SAFE_RECOVERY, LAND


def check_stage_map(stages: Mapping[int, str]) -> dict[int, str]:
    """Validate a custom_mode -> name map: ids in [0, 2^32), names non-empty ASCII ≤ 32 chars."""
    out: dict[int, str] = {}
    for mode, name in stages.items():
        if not isinstance(mode, int) or not 0 <= mode < 2**32:
            raise ValueError(f"stage map: custom_mode must be an int in [0, 2^32); got {mode!r}")
        if not isinstance(name, str) or not name or len(name) > 32 or not name.isascii():
            raise ValueError(
                f"stage map: name of mode {mode} must be 1..32 ASCII characters "
                f"(AVAILABLE_MODES.mode_name is char[35]); got {name!r}"
            )
        out[mode] = name
    if not out:
        raise ValueError("stage map: expected at least one stage; got an empty map")
    return out


def custom_mode_map(stages: Mapping[int, str] = DEFAULT_STAGES) -> dict[str, dict[str, str]]:
    """The ``~/.pymavlink/custom_mode_map.json`` content that makes MAVProxy print stage names.

    pymavlink keys it by MAV_TYPE (2 = quadrotor), then by custom_mode, both as strings.
    """
    return {"2": {str(mode): name for mode, name in sorted(check_stage_map(stages).items())}}


def install_custom_mode_map(
    directory: str | Path | None = None, *, stages: Mapping[int, str] = DEFAULT_STAGES
) -> Path:
    """Write `custom_mode_map` to ``directory/custom_mode_map.json`` (default ``~/.pymavlink``).

    pymavlink reads it when ``mavutil`` is imported, so MAVProxy started afterwards prints
    "Mode INSPECT" instead of ArduCopter names. An existing map for other vehicle types is kept.
    """
    folder = Path(directory) if directory is not None else Path.home() / ".pymavlink"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "custom_mode_map.json"
    data: dict = {}
    if path.exists():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: existing custom mode map is not valid JSON ({exc})") from exc
    data.update(custom_mode_map(stages))
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


@dataclass(frozen=True)
class Stage:
    """The mission stage: ``id`` is the MAVLink custom_mode, ``name`` what a person reads."""

    id: int
    name: str


class LandedState(IntEnum):
    """MAV_LANDED_STATE values (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class Health:
    """Health of the inputs the mission depends on (SYS_STATUS sensor bits).

    Attributes
    ----------
    navdata : bool
        Navdata arrives and is fresh (IMU, ultrasound, optical flow).
    vision : bool
        The camera stream arrives and the active localisation source tracks.
    tracker : bool
        The object/pad/face tracker holds its target (False when none is asked for and lost).
    tracker_enabled : bool
        A tracker is in use this stage (SYS_STATUS "enabled" bit).
    """

    navdata: bool = True
    vision: bool = True
    tracker: bool = True
    tracker_enabled: bool = False


@dataclass(frozen=True)
class LabOrigin:
    """Geodetic anchor of the world frame, so maps can show the drone.

    The world's x axis points ``heading`` (rad, clockwise from true north, the compass convention);
    positions are projected on the local tangent plane (flat earth, fine over a lab's tens of metres).
    """

    # Default: roughly Bayonne, France, where LaboREM lives (thesis §1.4); a lab sets its own.
    lat_deg: float = 43.48
    lon_deg: float = -1.51
    alt_m: float = 20.0  # above mean sea level
    heading: float = 0.0

    def __post_init__(self) -> None:
        for name, value, lo, hi in (
            ("lat_deg", self.lat_deg, -90.0, 90.0),
            ("lon_deg", self.lon_deg, -180.0, 180.0),
            ("alt_m", self.alt_m, -1000.0, 10000.0),
            ("heading", self.heading, -2 * math.pi, 2 * math.pi),
        ):
            if not math.isfinite(value) or not lo <= value <= hi:
                raise ValueError(f"LabOrigin.{name}: expected a finite value in [{lo}, {hi}]; got {value!r}")


@dataclass(frozen=True, eq=False)
class VehicleSnapshot:
    """Everything the bridge streams, sampled once per executive tick.

    Attributes
    ----------
    t : float
        Executive clock (s) when the snapshot was taken.
    estimate : StateEstimate or None
        The EKF state in the z-up world frame (None before the estimator has initialised; pose
        streams are then not sent).
    stage : Stage
        Current mission stage (MAVLink custom_mode).
    armed : bool
        Motors may spin (the AR.Drone is "armed" from take-off to touchdown).
    landed : LandedState
        Ground / take-off / in air / landing.
    battery : float
        Remaining charge, fraction in [0, 1] (navdata).
    battery_low : bool
        The firmware's or the mission's low-battery flag.
    health : Health
        Navdata, vision and tracker health.
    home_world : tuple of 3 float
        Position of the landing pad (m, world z-up); the world origin unless the lab says otherwise.
    instrument : int
        Index of the instrument the mission is working on (-1 = none).
    failsafe : str
        Name of the active failsafe ("" = none).
    named_values : Mapping[str, float]
        Extra figures streamed as NAMED_VALUE_FLOAT (names ≤ 10 chars), e.g. ``{"map_scale": 1.02,
        "trk_score": 0.91, "src": 1, "m_confuse": 0.3}``.
    """

    t: float
    estimate: StateEstimate | None
    stage: Stage
    armed: bool = False
    landed: LandedState = LandedState.ON_GROUND
    battery: float = 1.0
    battery_low: bool = False
    health: Health = field(default_factory=Health)
    home_world: tuple[float, float, float] = (0.0, 0.0, 0.0)
    instrument: int = -1
    failsafe: str = ""
    named_values: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not math.isfinite(self.t):
            raise ValueError(f"VehicleSnapshot.t: expected a finite time (s); got {self.t!r}")
        if not 0.0 <= self.battery <= 1.0:
            raise ValueError(f"VehicleSnapshot.battery: expected a fraction in [0, 1]; got {self.battery!r}")
        for name in self.named_values:
            if not isinstance(name, str) or not 0 < len(name) <= 10 or not name.isascii():
                raise ValueError(
                    f"VehicleSnapshot.named_values: names must be 1..10 ASCII characters "
                    f"(NAMED_VALUE_FLOAT.name is char[10]); got {name!r}"
                )
