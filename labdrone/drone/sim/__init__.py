"""labdrone.drone.sim: the simulated AR.Drone 2.0 in a remote-lab room.

- `SimDrone`: the `SteppedDrone` the executive flies in simulation (``step_to(t)``), plus
  `SimDrone.poll_visual_poses` for the `SimSlamSensor` output and `SimDrone.truth`
  (`GroundTruth`, for tests and flight records only).
- `Renderer`: the cameras' images of the lab and the true homographies of its planes.
- `Scene`/`Plane`: the room as textured planes; `SimConfig`: the ``[sim]`` section.
"""

from .camera import CameraPipeline, FrameTicket
from .config import SimConfig, parse_sim_config
from .drone import PCMD_PERIOD_S, STEP_S, SimDrone
from .dynamics import Plant, PlantInput, PlantState
from .firmware import Firmware
from .navdata import NavdataModel, NavdataReading
from .render import Renderer
from .slam_sensor import SimSlamSensor, SlamMap
from .truth import FrameRecord, GroundTruth, TruthEvent, TruthSample
from .world import Plane, Scene

__all__ = [
    "SimDrone",
    "STEP_S",
    "PCMD_PERIOD_S",
    "Renderer",
    "Scene",
    "Plane",
    "SimConfig",
    "parse_sim_config",
    "Plant",
    "PlantInput",
    "PlantState",
    "Firmware",
    "NavdataModel",
    "NavdataReading",
    "CameraPipeline",
    "FrameTicket",
    "SimSlamSensor",
    "SlamMap",
    "GroundTruth",
    "TruthSample",
    "TruthEvent",
    "FrameRecord",
]
