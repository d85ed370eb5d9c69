"""The teacher's head in the simulated drone cameras: a textured 3D face mesh on the portrait.

The lab's ``[teacher]`` is a planar portrait (`labdrone.lab.TeacherConfig`: scikit-image's
astronaut, printed at life size). A flat photograph has no 3D structure, so a head-pose
estimator fitting a 3D face model to its landmarks finds it facing the camera from any side: the
out-of-plane turn of a flat face is not observable (the foreshortening of a 0.14 m face at 1.2 m
is within a pixel). The teacher call must see the teacher turn the head (thesis §4.7.2, Fig.
4.21), so the simulator draws the same photograph as a 3D mesh over the portrait's face:
`labdrone.drone.sim.face_mesh.astronaut_face` (the synthetic student's face: the photo's 68
landmarks lifted to the mean 3D face model's depths, a forehead row and a head ring covering hair
and neck, triangulated; here the ring lies on the picture, so the mesh joins it seamlessly), posed
by the portrait's head frame (`TeacherConfig.face_to_world`: the
plane frame moved to the midpoint of the outer eye corners, ``face_px``). Its head pose is
therefore the plane's pose: when the portrait turns along its ``path`` the head turns with it, and
the face pipeline sees the nose and the cheeks move as on a real head.

`TeacherHead.draw` paints the mesh into a pinhole image after the planes (it is the nearest thing
on that side of the room; nothing occludes it): each pixel of a triangle takes the photo pixel of
the triangle's affine map (piecewise-affine texture mapping, triangles far to near). Culled when
the camera is behind the face plane or a vertex is behind the near plane.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.lab import LabConfig, TeacherConfig

from .face_mesh import MeshWarper, astronaut_face, astronaut_photo

__all__ = ["TeacherHead", "teacher_head"]

_NEAR_M = 0.05
_RING_POINTS = 20


class TeacherHead:
    """The textured head mesh of the lab's teacher (module docstring).

    Parameters
    ----------
    teacher : TeacherConfig
        Where the portrait is and where its face is on it (``face_px``).
    """

    def __init__(self, teacher: TeacherConfig) -> None:
        self.teacher = teacher
        face = astronaut_face(ring_points=_RING_POINTS)
        vertices = face.vertices_head(0.0, 1.0)  # (N, 3) m in H: the photo as it smiles
        # the head ring (hair, neck: the last vertices) lies on the portrait (H's z = 0 is the
        # plane of the eye corners), so the mesh meets the flat picture without a seam
        vertices[-_RING_POINTS:, 2] = 0.0
        self.vertices_head = vertices
        self.vertices_px = face.vertices_px  # (N, 2) px in the photo
        n = len(self.vertices_px)
        self.triangles = MeshWarper(self.vertices_px, size=(8, 8), head_vertices=np.ones(n, bool)).triangles
        # grey level 0 is the renderer's "unpainted" (as the portrait's texture, assets.teacher_image)
        self.photo = np.maximum(cv2.cvtColor(astronaut_photo(), cv2.COLOR_BGR2GRAY), 1)
        self._size = _portrait_size(teacher)

    def head_to_world(self, t: float) -> NDArray[np.float64]:
        """(4, 4) head frame H -> world at ``t`` (s): the portrait's face frame."""
        return self.teacher.face_to_world(t, image_size_px=self._size)

    def draw(self, image: NDArray[np.uint8], k: NDArray[np.float64], world_to_camera: NDArray[np.float64],
             t: float) -> bool:
        """Paint the head into the pinhole ``image`` (H, W) uint8 of intrinsics ``k`` (3, 3) seen
        from ``world_to_camera`` (4, 4) at ``t`` (s); returns whether anything was drawn."""
        h2c = world_to_camera @ self.head_to_world(t)
        # the camera must be on the face's side: H's z points into the head, away from a viewer
        # (the camera centre in H, -R' t, has z < 0)
        if float(h2c[:3, 2] @ h2c[:3, 3]) <= 0.0:
            return False
        p = self.vertices_head @ h2c[:3, :3].T + h2c[:3, 3]
        if float(p[:, 2].min()) < _NEAR_M:
            return False
        uv = np.column_stack([k[0, 0] * p[:, 0] / p[:, 2] + k[0, 2], k[1, 1] * p[:, 1] / p[:, 2] + k[1, 2]])
        h_img, w_img = image.shape[:2]
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        x0, y0 = max(int(np.floor(lo[0])), 0), max(int(np.floor(lo[1])), 0)
        x1, y1 = min(int(np.ceil(hi[0])) + 1, w_img), min(int(np.ceil(hi[1])) + 1, h_img)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return False
        tri = self.triangles
        d = uv[tri] - np.array([x0, y0])  # (T, 3, 2) in the box
        dh = np.concatenate([d, np.ones((len(tri), 3, 1))], axis=2)
        ok = np.abs(np.linalg.det(dh)) > 1e-9
        coeffs = np.zeros((256, 3, 2))
        coeffs[np.flatnonzero(ok)] = np.linalg.solve(dh[ok], self.vertices_px[tri[ok]])
        ids = np.full((y1 - y0, x1 - x0), 255, np.uint8)
        fixed = np.round(d * 16.0).astype(np.int32)
        for j in np.argsort(-p[tri, 2].mean(axis=1)):  # far first, near on top
            if ok[j]:
                cv2.fillConvexPoly(ids, fixed[j], int(j), cv2.LINE_8, 4)
        covered = ids != 255
        if not covered.any():
            return False
        yy, xx = np.nonzero(covered)
        c = coeffs[ids[yy, xx]]  # (M, 3, 2): [x y 1] @ c = source (u, v)
        src = xx[:, None] * c[:, 0, :] + yy[:, None] * c[:, 1, :] + c[:, 2, :]
        values = cv2.remap(self.photo, src[:, 0].astype(np.float32).reshape(1, -1),
                           src[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
        image[y0 + yy, x0 + xx] = values.reshape(-1)
        return True


def _portrait_size(teacher: TeacherConfig) -> tuple[int, int]:
    img = cv2.imread(str(teacher.image), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"TeacherHead: cannot read the teacher image {teacher.image}")
    return img.shape[1], img.shape[0]


def teacher_head(lab: LabConfig) -> TeacherHead | None:
    """The lab's teacher head, or None (no teacher today, or no ``face_px`` to put it on)."""
    teacher = lab.teacher
    if not teacher.present or teacher.face_px is None:
        return None
    return TeacherHead(teacher)
