"""labdrone.perception: camera models, planar-object detection, tracking and homography pose.

Thesis §3.5-3.7: a planar object (an instrument's front panel, the landing pad) is detected by
template matching on an image pyramid, tracked by ECC, re-detected by SIFT when near, and the
camera's pose relative to it is recovered from the homography. The stateful service is
`PlanarTracker`; `TrackResult` is what crosses into the behaviours and the estimator.
"""

from labdrone.perception.camera import ARDRONE2_FRONT_640X360, CameraModel
from labdrone.perception.detection import Detection, TemplateDetector
from labdrone.perception.ecc import EccAligner, EccResult
from labdrone.perception.homography_pose import (
    ObjectPose,
    homography_from_pose,
    pose_covariance,
    pose_difference,
    pose_from_homography,
    predict_homography,
    project_object_corners,
    rotation_from_homography,
)
from labdrone.perception.placement import (
    body_covariance_in_world,
    body_to_world_from_object,
    camera_to_world_from_object,
    object_to_world_from_drone,
)
from labdrone.perception.plausibility import PlausibilityLimits
from labdrone.perception.sift_matching import SiftMatch, SiftMatcher
from labdrone.perception.template import (
    Template,
    load_template,
    make_template,
    save_template,
    template_from_config,
    to_gray,
)
from labdrone.perception.tracking import (
    SIMULATOR_CORNER_SIGMA_PX,
    PlanarTracker,
    TrackerParams,
    TrackMethod,
    TrackResult,
    TrackStatus,
)

__all__ = [
    "ARDRONE2_FRONT_640X360",
    "CameraModel",
    "Detection",
    "TemplateDetector",
    "EccAligner",
    "EccResult",
    "ObjectPose",
    "homography_from_pose",
    "pose_covariance",
    "pose_difference",
    "pose_from_homography",
    "predict_homography",
    "project_object_corners",
    "rotation_from_homography",
    "body_covariance_in_world",
    "body_to_world_from_object",
    "camera_to_world_from_object",
    "object_to_world_from_drone",
    "PlausibilityLimits",
    "SiftMatch",
    "SiftMatcher",
    "Template",
    "load_template",
    "make_template",
    "save_template",
    "template_from_config",
    "to_gray",
    "PlanarTracker",
    "TrackerParams",
    "SIMULATOR_CORNER_SIGMA_PX",
    "TrackMethod",
    "TrackResult",
    "TrackStatus",
]
