"""labdrone.behaviours: the py_trees leaves of LabDrone missions and the kit they are built with.

The kit (`ports`, `blackboard`, `base`) is what the executive's registry builds nodes from; the
leaves are grouped by mission concern (`flight`, `conditions`). `LEAVES` lists every leaf class the
executive registers by default.
"""

from .base import Leaf, SupportsNow
from .blackboard import Blackboard
from .conditions import BatteryAbove, IsFlying, NavdataAlive
from .flight import Hover, Land, TakeOff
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
]

LEAVES: tuple[type[Leaf], ...] = (TakeOff, Land, Hover, BatteryAbove, NavdataAlive, IsFlying)
