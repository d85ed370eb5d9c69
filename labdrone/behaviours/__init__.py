"""labdrone.behaviours: the py_trees leaves of LabDrone missions and the kit they are built with.

The kit (`ports`, `blackboard`, `base`) is what the executive's registry builds nodes from; the
leaves are grouped by mission concern (`flight`, `conditions`; the inspection mission's
`localisation`, `mapless` (no world source: the real drone), `navigation`, `inspection`, `landing`, `failsafe`, which act through the
``mission`` service, `labdrone.executive.mission.MissionContext`). `LEAVES` lists every leaf class the
executive registers by default.
"""

from .base import Leaf, SupportsNow
from .blackboard import Blackboard
from .conditions import BatteryAbove, IsFlying, NavdataAlive
from .failsafe import CommandRequested, GroundLinkAlive, MotorsOff, SetFailsafe
from .flight import Hover, Land, TakeOff
from .inspection import ApproachInstrument, InspectInstrument, LocaliseInstrument, SearchInstrument, TrackingGood
from .landing import AlignOverPad, FindPad
from .localisation import InitialiseLocalisation, LocalisationAlive, MapScaleGood, SetStage
from .mapless import DeadReckoningBounded, HasMapSource, LeaveInstrument, PadFix, PlaceInstrument
from .mission_leaf import FlightLeaf, MissionLeaf
from .navigation import FlyTo, GoHome
from .navdata import NavdataCache
from .ports import NO_DEFAULT, PORT_TYPES, Literal, PortError, PortSpec, PortValues, Ref, check_port_value

__all__ = [
    "LEAVES",
    "Leaf",
    "SupportsNow",
    "Blackboard",
    "NavdataCache",
    "PortSpec",
    "PortValues",
    "PortError",
    "Literal",
    "Ref",
    "NO_DEFAULT",
    "PORT_TYPES",
    "check_port_value",
    "TakeOff",
    "Land",
    "Hover",
    "BatteryAbove",
    "NavdataAlive",
    "IsFlying",
    "MissionLeaf",
    "FlightLeaf",
    "SetStage",
    "InitialiseLocalisation",
    "MapScaleGood",
    "LocalisationAlive",
    "HasMapSource",
    "DeadReckoningBounded",
    "PadFix",
    "PlaceInstrument",
    "LeaveInstrument",
    "FlyTo",
    "GoHome",
    "SearchInstrument",
    "LocaliseInstrument",
    "ApproachInstrument",
    "InspectInstrument",
    "TrackingGood",
    "FindPad",
    "AlignOverPad",
    "GroundLinkAlive",
    "CommandRequested",
    "SetFailsafe",
    "MotorsOff",
]

LEAVES: tuple[type[Leaf], ...] = (
    TakeOff, Land, Hover, BatteryAbove, NavdataAlive, IsFlying,
    SetStage, InitialiseLocalisation, MapScaleGood, LocalisationAlive, FlyTo, GoHome,
    SearchInstrument, LocaliseInstrument, ApproachInstrument, InspectInstrument, TrackingGood,
    FindPad, AlignOverPad, GroundLinkAlive, CommandRequested, SetFailsafe, MotorsOff,
    HasMapSource, DeadReckoningBounded, PadFix, PlaceInstrument, LeaveInstrument,
)
