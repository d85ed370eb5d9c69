"""labdrone.autopilot: four PID loops, setpoints and the reached rule, loop analysis.

Thesis §3.4.4 and §3.7.3; tum_ardrone's ``DroneController`` and ``KIFlyTo`` (reference/tum-ardrone.md),
without its unwrapped-yaw fault. Import ``labdrone.autopilot.loop_analysis`` (python-control) and
``labdrone.autopilot.tune_command`` explicitly: the flight path does not need them.
"""

from labdrone.autopilot.closed_loop import ClosedLoopRun, simulate_closed_loop, step_figures
from labdrone.autopilot.controller import LOST_SOURCES, Autopilot, AutopilotStatus
from labdrone.autopilot.gains import AXES, PARAMETER_TABLE, AutopilotGains, AxisGains, flown_gain_sets, precision_gains
from labdrone.autopilot.pid import PidAxis, PidTerms
from labdrone.autopilot.reached import ReachCriteria, ReachMonitor
from labdrone.autopilot.setpoint import (
    LandmarkSetpoint,
    Setpoint,
    fronto_parallel_camera_to_object,
    landmark_setpoint,
)

__all__ = [
    "AXES",
    "PARAMETER_TABLE",
    "Autopilot",
    "AutopilotGains",
    "AutopilotStatus",
    "AxisGains",
    "ClosedLoopRun",
    "LOST_SOURCES",
    "LandmarkSetpoint",
    "PidAxis",
    "PidTerms",
    "ReachCriteria",
    "ReachMonitor",
    "Setpoint",
    "flown_gain_sets",
    "fronto_parallel_camera_to_object",
    "landmark_setpoint",
    "precision_gains",
    "simulate_closed_loop",
    "step_figures",
]
