"""labdrone.estimation: the drone's state (EKF with delay compensation), map scale.

Public names (see each module for shapes, units and frames):

- `Estimator`, `EstimatorConfig`, `Correction` — the service the executive drives each tick.
- `StateEstimate`, `STATE_NAMES` — what it returns.
- `DroneEkf`, `CorrectionResult` — the 10-state filter on filterpy.
- `PredictionParams`, `ProcessNoise`, `MeasurementNoise` — model constants.
- `MapScaleEstimator`, `ScaleSample`, `closed_form_scale` — thesis eq. 3.9-3.11.
- `MapAlignment` — a visual map's frame in the world.
- `AltitudeObserver`, `NavdataObserver` — navdata observation models, floor step vs kick.
- `object_pose_observation` — landmark-relative poses as world observations.
"""

from .ekf import CorrectionResult, DroneEkf
from .estimator import Correction, Estimator, EstimatorConfig
from .map_alignment import MapAlignment
from .model import ProcessNoise
from .navdata_model import AltitudeObserver, NavdataObserver
from .noise import MeasurementNoise
from .object_pose import object_pose_observation
from .params import PredictionParams
from .scale import MapScaleEstimator, ScaleSample, closed_form_scale
from .state import STATE_NAMES, StateEstimate

__all__ = [
    "Estimator",
    "EstimatorConfig",
    "Correction",
    "StateEstimate",
    "STATE_NAMES",
    "DroneEkf",
    "CorrectionResult",
    "PredictionParams",
    "ProcessNoise",
    "MeasurementNoise",
    "MapScaleEstimator",
    "ScaleSample",
    "closed_form_scale",
    "MapAlignment",
    "AltitudeObserver",
    "NavdataObserver",
    "object_pose_observation",
]
