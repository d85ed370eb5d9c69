"""labdrone.perception.faces: the student's (or teacher's) face from a camera (thesis §4.4).

dlib's HOG face detector, tracked by searching near the last face (`FaceDetector`, `FaceTracker`);
dlib's 68 landmarks (`LandmarkPredictor`); the head pose by PnP against a 3D face model, EPnP to
start and Levenberg-Marquardt while tracking (`HeadPoseEstimator`, `HeadPose`), with the model
adapted to the person on neutral frames (`adapt_shape`, eq. 4.3); brow lowering (AU4), smile and
head speed against a per-person neutral baseline (`FacePipeline`, `FaceCues`).

The default 3D model is the 68-landmark mean shape (`FaceModel.mean68`); CANDIDE-3 with the
thesis' correspondence is `FaceModel.candide3`.
"""

from labdrone.perception.faces.cues import (
    ExpressionMeasures,
    HeadMotion,
    HysteresisEvent,
    NeutralBaseline,
    au4_change,
    expression_measures,
    frontalise,
    neutral_baseline,
    smile_change,
)
from labdrone.perception.faces.detector import MIN_FACE_PX, FaceBox, FaceDetector
from labdrone.perception.faces.head_pose import (
    HeadPose,
    HeadPoseEstimator,
    PoseMethod,
    PoseParams,
    head_to_camera_from_angles,
    line_of_sight_rotation,
    pose_angles,
)
from labdrone.perception.faces.landmarks import LandmarkPredictor, predictor_path
from labdrone.perception.faces.model import (
    DLIB_TO_CANDIDE,
    CandideModel,
    CandideUnit,
    FaceModel,
    ModelFormatError,
    load_candide3,
    load_mean68,
)
from labdrone.perception.faces.pipeline import CueParams, FaceCues, FacePipeline, FacePipelineParams
from labdrone.perception.faces.shape_fit import ShapeFit, adapt_shape
from labdrone.perception.faces.tracker import FaceObservation, FaceSearch, FaceTracker, FaceTrackerParams

__all__ = [
    "ExpressionMeasures",
    "HeadMotion",
    "HysteresisEvent",
    "NeutralBaseline",
    "au4_change",
    "expression_measures",
    "frontalise",
    "neutral_baseline",
    "smile_change",
    "MIN_FACE_PX",
    "FaceBox",
    "FaceDetector",
    "HeadPose",
    "HeadPoseEstimator",
    "PoseMethod",
    "PoseParams",
    "head_to_camera_from_angles",
    "line_of_sight_rotation",
    "pose_angles",
    "LandmarkPredictor",
    "predictor_path",
    "DLIB_TO_CANDIDE",
    "CandideModel",
    "CandideUnit",
    "FaceModel",
    "ModelFormatError",
    "load_candide3",
    "load_mean68",
    "CueParams",
    "FaceCues",
    "FacePipeline",
    "FacePipelineParams",
    "ShapeFit",
    "adapt_shape",
    "FaceObservation",
    "FaceSearch",
    "FaceTracker",
    "FaceTrackerParams",
]
