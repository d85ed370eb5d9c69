"""labdrone.behaviours: the drone's py_trees leaves, built on `labdrone.bt`.

The leaves are grouped by mission concern (`flight`, `conditions`; the inspection mission's
`localisation`, `mapless` (no world source: the real drone), `navigation`, `inspection`, `landing`, `failsafe`,
`teacher` (the teacher call and the interventions, thesis §4.7), which act through the
``mission`` service, `labdrone.executive.mission.MissionContext`). `LEAVES` lists every leaf class;
`drone_registry` is BT.CPP's built-in nodes plus these, and `MissionServices` what they are built
with.
"""

from labdrone.bt.base import Leaf

from .conditions import BatteryAbove, IsFlying, NavdataAlive
from .failsafe import CommandRequested, GroundLinkAlive, MotorsOff, SetFailsafe
from .flight import Hover, Land, TakeOff
from .inspection import ApproachInstrument, InspectInstrument, LocaliseInstrument, SearchInstrument, TrackingGood
from .landing import AlignOverPad, FindPad
from .localisation import InitialiseLocalisation, LocalisationAlive, MapScaleGood, SetStage
from .mapless import DeadReckoningBounded, HasMapSource, LeaveInstrument, PadFix, PlaceInstrument
from .mission_leaf import FlightLeaf, MissionLeaf
from .navdata import NavdataCache
from .navigation import FlyTo, GoHome
from .registry import SERVICE_NAMES, MissionServices, drone_registry
from .teacher import (FindTeacherFace, FlyToTeacher, HoldOnTeacher, InterventionRequested, StartTeacherCall,
                      StudentNeedsHelp, TeacherCallAllowed)

__all__ = [
    "LEAVES",
    "MissionServices",
    "SERVICE_NAMES",
    "drone_registry",
    "NavdataCache",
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
    "StudentNeedsHelp",
    "InterventionRequested",
    "TeacherCallAllowed",
    "StartTeacherCall",
    "FlyToTeacher",
    "FindTeacherFace",
    "HoldOnTeacher",
]

LEAVES: tuple[type[Leaf], ...] = (
    TakeOff, Land, Hover, BatteryAbove, NavdataAlive, IsFlying,
    SetStage, InitialiseLocalisation, MapScaleGood, LocalisationAlive, FlyTo, GoHome,
    SearchInstrument, LocaliseInstrument, ApproachInstrument, InspectInstrument, TrackingGood,
    FindPad, AlignOverPad, GroundLinkAlive, CommandRequested, SetFailsafe, MotorsOff,
    HasMapSource, DeadReckoningBounded, PadFix, PlaceInstrument, LeaveInstrument,
    StudentNeedsHelp, InterventionRequested, TeacherCallAllowed, StartTeacherCall, FlyToTeacher, FindTeacherFace,
    HoldOnTeacher,
)
