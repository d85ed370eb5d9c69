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
- Student affect (thesis §4.5-4.6): `Frame`, `MassFunction` and the rules `dempster`, `yager`,
  `conjunctive`, `combine`, `discount`, `decide` (`evidence`); `AffectEstimator`, `CueSample`,
  `AffectResult` (`affect`); `SessionEvent`, `read_session_events`, `load_session_events`.
"""

from .affect import EVIDENCE_NAMES, AffectEstimator, AffectResult, CueSample
from .ekf import CorrectionResult, DroneEkf
from .estimator import Correction, Estimator, EstimatorConfig
from .evidence import (
                       EvidenceError,
                       Frame,
                       MassFunction,
                       TotalConflictError,
                       combine,
                       conjunctive,
                       decide,
                       dempster,
                       discount,
                       yager,
)
from .map_alignment import MapAlignment
from .model import ProcessNoise
from .navdata_model import AltitudeObserver, NavdataObserver
from .noise import MeasurementNoise
from .object_pose import object_pose_observation
from .params import PredictionParams
from .scale import MapScaleEstimator, ScaleSample, closed_form_scale
from .session_events import SessionEvent, load_session_events, read_session_events
from .state import STATE_NAMES, StateEstimate

__all__ = [
    "AffectEstimator",
    "AffectResult",
    "CueSample",
    "EVIDENCE_NAMES",
    "Frame",
    "MassFunction",
    "EvidenceError",
    "TotalConflictError",
    "dempster",
    "yager",
    "conjunctive",
    "combine",
    "discount",
    "decide",
    "SessionEvent",
    "read_session_events",
    "load_session_events",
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
