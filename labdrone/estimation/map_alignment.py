"""Alignment of a world localisation source's map frame with the world frame.

A monocular map (PTAM in the thesis, `VisualPose`) has its own origin, orientation and scale.
tum_ardrone aligns it with the filter when tracking starts: yaw offset from the first frame,
roll/pitch offsets averaged, position offset from the first frame, and ``world = offset +
scale * visual`` (reference/tum-ardrone.md). Here, in rigid-transform form:

- ``map_to_world`` rotation: averaged over the first ``frames_to_align`` consecutive tracked frames,
  each giving ``R_map_to_world = R_body_to_world(filter) R_camera_to_body R_camera_to_map^T``;
- a fixpoint: a camera position in the map ``p_fix_map`` and the same point in the world
  ``p_fix_world`` (the filter's camera position), both averaged over the same frames (tum takes
  the first frame alone, whose noise then stays in the map offset for the whole flight);
- ``p_cam_world = p_fix_world + R_map_to_world (p_cam_map - p_fix_map) / lam`` with ``lam`` the map
  scale of eq. 3.8 (map units per metre), then the body centre is ``p_cam_world - R_body_to_world
  p_cam_body`` (the camera is 0.2 m ahead of the body centre).

While the scale is still being estimated (the source does not correct the filter yet) a new
``lam`` only rescales displacements from the fixpoint of the alignment, taken when the filter was
freshly initialised. Once the source corrects the filter, a new ``lam`` moves the fixpoint to the
newest camera position (tum's scaling fixpoint), mapped with the old scale, so the present pose
does not jump; only the (small, the scale being good) change of scale times the distance to the
old fixpoint enters the offset. Taking the filter's position as the new fixpoint instead would
inject the filter's own error into the offset at every scale update (a random walk).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..drone.types import VisualPose
from labdrone.geometry import Mat3, Mat4, Vec3, matrix_to_euler

__all__ = ["MapAlignment", "nearest_rotation"]


def nearest_rotation(m: NDArray[np.float64]) -> Mat3:
    """The rotation matrix closest (Frobenius) to ``m`` (3, 3): chordal mean of summed rotations."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


class MapAlignment:
    """``map_to_world`` similarity of one visual map.

    Parameters
    ----------
    camera_to_body : ndarray (4, 4)
        Extrinsics of the camera the visual source uses.
    frames_to_align : int
        Consecutive tracked frames needed before the source is used (tum: 3).
    """

    def __init__(self, camera_to_body: Mat4, *, frames_to_align: int = 3) -> None:
        self.camera_to_body = np.asarray(camera_to_body, dtype=float)
        if self.camera_to_body.shape != (4, 4):
            raise ValueError(f"MapAlignment: camera_to_body must be (4, 4); got {self.camera_to_body.shape}")
        if frames_to_align < 1:
            raise ValueError(f"MapAlignment: frames_to_align must be >= 1; got {frames_to_align!r}")
        self.frames_to_align = frames_to_align
        self.reset()

    def reset(self) -> None:
        """Forget the alignment (a new map)."""
        self.map_to_world: Mat3 | None = None
        self.p_fix_map: Vec3 = np.zeros(3)
        self.p_fix_world: Vec3 = np.zeros(3)
        self.scale = 1.0
        self.consecutive = 0
        self._rotations: list[Mat3] = []
        self._pairs: list[tuple[Vec3, Vec3]] = []

    @property
    def aligned(self) -> bool:
        return self.map_to_world is not None

    @property
    def usable(self) -> bool:
        """Aligned and tracking for ``frames_to_align`` consecutive frames."""
        return self.aligned and self.consecutive >= self.frames_to_align

    def track(self, pose: VisualPose, body_to_world: Mat4, scale: float) -> None:
        """Count ``pose`` and, while not aligned, use it with the filter's ``body_to_world`` (4, 4)
        at the pose's capture time to build the alignment."""
        if not pose.tracking:
            self.consecutive = 0
            self._rotations.clear()
            self._pairs.clear()
            return
        self.consecutive += 1
        if self.aligned:
            return
        r_c2b = self.camera_to_body[:3, :3]
        r_b2w = body_to_world[:3, :3]
        self._rotations.append(r_b2w @ r_c2b @ np.asarray(pose.camera_to_map).T)
        self._pairs.append((np.asarray(pose.position_map, dtype=float),
                            r_b2w @ self.camera_to_body[:3, 3] + body_to_world[:3, 3]))
        if len(self._rotations) >= self.frames_to_align:
            self.map_to_world = nearest_rotation(sum(self._rotations))
            self.scale = scale
            self.p_fix_map = np.mean([m for m, _ in self._pairs], axis=0)
            self.p_fix_world = np.mean([w for _, w in self._pairs], axis=0)
            self._rotations.clear()
            self._pairs.clear()

    def height_map(self, position_map: Vec3) -> float:
        """Camera height along the world vertical, in map units (for the scale estimator)."""
        if self.map_to_world is None:
            return math.nan
        return float(self.map_to_world[2] @ np.asarray(position_map, dtype=float))

    def set_scale(self, scale: float, position_map: Vec3, *, keep_present: bool) -> None:
        """Switch to a new map scale (map units per metre). With ``keep_present`` the camera at
        ``position_map`` (its newest map position) stays where the old scale put it; without, the
        alignment's fixpoint is kept and displacements from it are rescaled."""
        if self.map_to_world is None or not (scale > 0.0 and math.isfinite(scale)):
            return
        if keep_present:
            p = np.asarray(position_map, dtype=float)
            self.p_fix_world = self._camera_world(p)
            self.p_fix_map = p.copy()
        self.scale = scale

    def _camera_world(self, position_map: Vec3) -> Vec3:
        return self.p_fix_world + self.map_to_world @ (position_map - self.p_fix_map) / self.scale

    def body_pose_world(self, pose: VisualPose) -> tuple[Vec3, float, float, float]:
        """(body position (3,) m world, roll, pitch, yaw rad) of an aligned visual pose."""
        if self.map_to_world is None:
            raise ValueError("MapAlignment.body_pose_world: the map is not aligned yet")
        r_b2w = self.map_to_world @ np.asarray(pose.camera_to_map) @ self.camera_to_body[:3, :3].T
        p_cam = self._camera_world(np.asarray(pose.position_map, dtype=float))
        roll, pitch, yaw = matrix_to_euler(r_b2w)
        return p_cam - r_b2w @ self.camera_to_body[:3, 3], roll, pitch, yaw
