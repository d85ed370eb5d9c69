"""labdrone.telemetry: the MAVLink bridge (streams out, commands in with ACKs, parameters,
ground-link watch, signing, tlog). See ``docs/mavlink.md``.

MAVLink 2 only: the bridge encodes and parses with pymavlink's ``development`` dialect (common +
AVAILABLE_MODES/CURRENT_MODE) directly, so it does not depend on ``MAVLINK20`` being set before
``pymavlink.mavutil`` is imported.
"""

from labdrone.telemetry.bridge import BRIDGE_PARAMS, BridgeOptions, Clock, MavlinkBridge, Severity
from labdrone.telemetry.commands import (
    CommandKind,
    CommandPolicy,
    GroundCommand,
    KILL_KINDS,
    TREE_KINDS,
    MavCmd,
    MavResult,
    StagePolicy,
    Verdict,
)
from labdrone.telemetry.ground_watch import GroundLinkWatch
from labdrone.telemetry.link import LinkStats, load_signing_key, parse_endpoint
from labdrone.telemetry.params import ParamError, ParameterStore, ParamSpec, ParamType, SetResult, specs_from_table
from labdrone.telemetry.snapshot import (
    DEFAULT_STAGES,
    Health,
    LabOrigin,
    LandedState,
    Stage,
    VehicleSnapshot,
    custom_mode_map,
    install_custom_mode_map,
)
from labdrone.telemetry.streams import DEFAULT_RATES_HZ
from labdrone.telemetry.tlog import TlogWriter
from labdrone.telemetry.video import (
    VideoCounts,
    VideoEndpoint,
    VideoOptions,
    VideoOut,
    check_recording_path,
    parse_video_url,
)

__all__ = [
    "BRIDGE_PARAMS",
    "BridgeOptions",
    "Clock",
    "MavlinkBridge",
    "Severity",
    "CommandKind",
    "CommandPolicy",
    "GroundCommand",
    "KILL_KINDS",
    "TREE_KINDS",
    "MavCmd",
    "MavResult",
    "StagePolicy",
    "Verdict",
    "GroundLinkWatch",
    "LinkStats",
    "load_signing_key",
    "parse_endpoint",
    "ParamError",
    "ParameterStore",
    "ParamSpec",
    "ParamType",
    "SetResult",
    "specs_from_table",
    "DEFAULT_STAGES",
    "Health",
    "LabOrigin",
    "LandedState",
    "Stage",
    "VehicleSnapshot",
    "custom_mode_map",
    "install_custom_mode_map",
    "DEFAULT_RATES_HZ",
    "TlogWriter",
    "VideoCounts",
    "VideoEndpoint",
    "VideoOptions",
    "VideoOut",
    "check_recording_path",
    "parse_video_url",
]
