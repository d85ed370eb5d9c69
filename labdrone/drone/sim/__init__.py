"""labdrone.drone.sim: the simulated AR.Drone 2.0 in a remote-lab room.

- `SimDrone`: the `SteppedDrone` the executive flies in simulation (``step_to(t)``), plus
  `SimDrone.poll_visual_poses` for the `SimSlamSensor` output and `SimDrone.truth`
  (`GroundTruth`, compact arrays, for tests and the executive's flight record only; behaviours
  never get it).
- `Renderer`: the cameras' images of the lab and the true homographies of its planes.
- `Scene`/`Plane`: the room as textured planes; `SimConfig`: the ``[sim]`` section.

Modelled (each configurable in ``[sim]``): on-board tilt/yaw-rate/climb loops with their own lags
(not the estimator's), linear + quadratic drag, tilt lift loss, climb/airspeed coupling, combined
tilt saturation, altitude ceiling, climb/descent asymmetry, wind with gusts, scheduled x/y/z/yaw
kicks (velocity impulses or hand displacements), collisions with
walls, ceiling and benches (emergency), crash on hard floor contact; the firmware's state machine,
flow-based hover hold (it drifts with the flow bias; without flow, over plain surfaces, it holds
on the accelerometers and the rotor-drag model and moves with the air), com watchdog and com-lost
landing, battery;
navdata at 200 / n Hz with noise/bias/yaw drift/flow dropouts over plain surfaces/ultrasound along
the tilted body axis onto floor and bench tops/delays/jitter/loss; frames on the cameras' own clocks;
camera exposure drift, noise, rolling shutter, motion blur, dropped and corrupted frames, optional
plumb-bob distortion; a SLAM sensor model with unknown scale, drift, loss and re-initialisation.

Not modelled: the firmware's ultrasound altitude hold (gaz = 0 holds the climb rate, not the
height above the floor), rotation about the optical axis in blur/rolling shutter, H.264 compression
artefacts other than lost-slice smears, lighting and shadows, magnetometer, ground effect.
"""

from .camera import CameraPipeline, FrameTicket
from .config import SimConfig, parse_sim_config
from .drone import PCMD_PERIOD_S, STEP_S, SimDrone
from .dynamics import Plant, PlantInput, PlantState
from .firmware import Firmware
from .navdata import NavdataModel, NavdataReading
from .render import Renderer
from .slam_sensor import SimSlamSensor, SlamMap
from .student import StudentScript, StudentTruth, SyntheticStudent, load_student_script, read_truth
from .truth import FrameRecord, GroundTruth, NavdataRecord, TruthEvent, TruthSample
from .world import EdgeSupport, Plane, Scene

__all__ = [
    "SimDrone",
    "STEP_S",
    "PCMD_PERIOD_S",
    "Renderer",
    "Scene",
    "Plane",
    "EdgeSupport",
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
    "NavdataRecord",
    "SyntheticStudent",
    "StudentTruth",
    "StudentScript",
    "load_student_script",
    "read_truth",
]
