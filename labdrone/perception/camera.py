"""Pinhole camera with plumb-bob distortion: intrinsics, projection, undistortion of points.

The model is OpenCV's (``cv2.projectPoints`` / ``cv2.undistortPoints``): camera frame x right,
y down, z along the optical axis (``labdrone.geometry``); pixel centres at integer
coordinates; distortion ``(k1, k2, p1, p2, k3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CameraModel",
    "ARDRONE2_FRONT_640X360",
    "check_points2d",
    "check_finite",
    "check_positive",
]

# ardrone_autonomy's sample front calibration at 640x360 (reference/ardrone2-protocol.md).
ARDRONE2_FRONT_640X360: dict[str, Any] = {
    "name": "front",
    "width": 640,
    "height": 360,
    "fx": 569.883,
    "fy": 568.007,
    "cx": 331.403,
    "cy": 135.879,
    "distortion": (-0.52663, 0.27436, 0.021143, -0.0063942, 0.0),
}


def check_points2d(name: str, points: Any) -> NDArray[np.float64]:
    """``points`` as a float (N, 2) array; raise ValueError naming ``name`` otherwise."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.shape[0] == 2:
        p = p.reshape(1, 2)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array of pixel coordinates; got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite; got {p!r}")
    return p


def check_finite(name: str, value: Any) -> float:
    """``value`` as a finite float; raise ValueError naming ``name`` otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number; got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number; got {value!r}")
    return v


def check_positive(name: str, value: Any) -> float:
    """``value`` as a finite float > 0; raise ValueError naming ``name`` otherwise."""
    v = check_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be a finite positive number; got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics of one camera (OpenCV pinhole + plumb-bob distortion).

    Attributes
    ----------
    width, height : int
        Image size (px).
    fx, fy : float
        Focal lengths (px).
    cx, cy : float
        Principal point (px, pixel centres at integer coordinates).
    distortion : ndarray (5,)
        Plumb-bob coefficients ``(k1, k2, p1, p2, k3)``; zeros for an ideal pinhole.
    name : str
        Which camera ("front", "bottom", ...), for messages.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))
    name: str = "camera"

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            v = getattr(self, key)
            if check_positive(f"CameraModel.{key}", v) != int(v):
                raise ValueError(f"CameraModel.{key} must be a positive integer (px); got {v!r}")
            object.__setattr__(self, key, int(v))
        for key in ("fx", "fy"):
            object.__setattr__(self, key, check_positive(f"CameraModel.{key}", getattr(self, key)))
        for key in ("cx", "cy"):
            object.__setattr__(self, key, check_finite(f"CameraModel.{key}", getattr(self, key)))
        d = np.asarray(self.distortion, dtype=float).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise ValueError(
                f"CameraModel.distortion must be 5 finite plumb-bob coefficients (k1, k2, p1, p2, k3); "
                f"got {self.distortion!r}"
            )
        d.setflags(write=False)
        object.__setattr__(self, "distortion", d)

    # ------------------------------------------------------------------ construction
    @classmethod
    def ardrone2_front(cls) -> "CameraModel":
        """The AR.Drone 2.0 front camera's default calibration at 640x360."""
        return cls(**ARDRONE2_FRONT_640X360)

    @classmethod
    def from_config(cls, cfg: Any, *, images_are_pinhole: bool | None = False) -> "CameraModel":
        """From a lab description camera (``labdrone.lab.CameraConfig``: name, width, height, fx,
        fy, cx, cy, distortion, render_distortion, ...); extra fields (rate, extrinsics) are
        ignored here.

        Parameters
        ----------
        cfg : CameraConfig
            One camera of the lab description.
        images_are_pinhole : bool or None
            Whether the images this model will be given are already pinhole (undistorted):
            ``False`` (default) for a real camera, whose images carry the calibrated distortion
            (the model keeps it and the tracker undistorts); ``True`` for undistorted images (the
            model has zero distortion); ``None`` to follow the simulator's rendering of this
            camera, ``not cfg.render_distortion``. Decided per camera: the simulator may render
            the front camera distorted and the bottom one pinhole.
        """
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if not hasattr(cfg, k)]
        if missing:
            raise ValueError(
                f"CameraModel.from_config: camera config {type(cfg).__name__} lacks {missing}; "
                "expected fields name, width, height, fx, fy, cx, cy, distortion"
            )
        name = str(getattr(cfg, "name", "camera"))
        if images_are_pinhole is None:
            if not hasattr(cfg, "render_distortion"):
                raise ValueError(
                    f"CameraModel.from_config({name}): images_are_pinhole=None follows cfg.render_distortion, "
                    f"which {type(cfg).__name__} lacks; pass True or False"
                )
            images_are_pinhole = not bool(cfg.render_distortion)
        distortion = getattr(cfg, "distortion", None)
        if images_are_pinhole or distortion is None:
            distortion = np.zeros(5)
        return cls(
            width=cfg.width,
            height=cfg.height,
            fx=cfg.fx,
            fy=cfg.fy,
            cx=cfg.cx,
            cy=cfg.cy,
            distortion=np.asarray(distortion, dtype=float),
            name=name,
        )

    def without_distortion(self) -> "CameraModel":
        """The same intrinsics with zero distortion (the model of an undistorted image)."""
        return CameraModel(self.width, self.height, self.fx, self.fy, self.cx, self.cy,
                           np.zeros(5), self.name)

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) intrinsic matrix (px)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> NDArray[np.float64]:
        """(3, 3) inverse of `K`."""
        return np.array(
            [[1.0 / self.fx, 0.0, -self.cx / self.fx], [0.0, 1.0 / self.fy, -self.cy / self.fy], [0.0, 0.0, 1.0]]
        )

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0.0))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in px, OpenCV's order."""
        return self.width, self.height

    # ------------------------------------------------------------------ geometry
    def project(self, p_cam: Any, *, distort: bool = True) -> NDArray[np.float64]:
        """Pixels (N, 2) of points (N, 3) or (3,) in the camera frame (m); ``distort=False`` gives
        the ideal pinhole pixels. Points must be in front of the camera (z > 0)."""
        p = np.asarray(p_cam, dtype=float).reshape(-1, 3)
        if np.any(p[:, 2] <= 0.0):
            raise ValueError(f"CameraModel.project({self.name}): points must have z > 0 (in front); got {p}")
        if distort and self.has_distortion:
            px, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.distortion)
            return px.reshape(-1, 2)
        x = p[:, 0] / p[:, 2]
        y = p[:, 1] / p[:, 2]
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=1)

    def undistort_points(self, pixels: Any) -> NDArray[np.float64]:
        """Ideal pinhole pixels (N, 2) (same K, no distortion) of observed pixels (N, 2)."""
        p = check_points2d("pixels", pixels)
        if not self.has_distortion:
            return p.copy()
        # The default 5 fixed-point iterations leave 0.02 px at the corners of this strong lens.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
        out = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.distortion, R=None, P=self.K, criteria=criteria)
        return out.reshape(-1, 2)

    def distort_points(self, ideal_pixels: Any) -> NDArray[np.float64]:
        """Observed pixels (N, 2) of ideal pinhole pixels (N, 2); inverse of `undistort_points`."""
        p = check_points2d("ideal_pixels", ideal_pixels)
        if not self.has_distortion:
            return p.copy()
        rays = np.column_stack([(p[:, 0] - self.cx) / self.fx, (p[:, 1] - self.cy) / self.fy, np.ones(len(p))])
        return self.project(rays, distort=True)

    def rays(self, pixels: Any) -> NDArray[np.float64]:
        """Unit bearing vectors (N, 3) in the camera frame of observed pixels (N, 2)."""
        p = self.undistort_points(pixels)
        r = np.column_stack([(p[:, 0] - self.cx) / self.fx, (p[:, 1] - self.cy) / self.fy, np.ones(len(p))])
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def rolling_shutter_map(self, omega_camera: Any, readout_s: float) -> NDArray[np.float64]:
        """(3, 3) affine map from the image at the frame's capture instant to the rolling-shutter image.

        Rows are read top to bottom over ``readout_s`` (s); the middle row ``H / 2`` is the one read
        at the capture time, row ``v`` ``readout_s (v - H / 2) / H`` later. While the camera turns at
        ``omega_camera`` (3,) (rad/s, camera frame), a static point near the optical axis moves at
        ``d(u, v)/dt = (-fx w_y, fy w_x)`` (from ``dp/dt = -w x p`` at p = (0, 0, 1)), so row ``v``
        is displaced by that velocity times its delay: ``u' = u + su (v - H/2)``,
        ``v' = v + sv (v - H/2)``. Rotation about the optical axis (w_z) and the camera's
        translation are neglected (small at inspection speeds)."""
        w = np.asarray(omega_camera, dtype=float).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ValueError(f"CameraModel.rolling_shutter_map({self.name}): omega_camera must be finite (3,) rad/s; got {w!r}")
        tr = check_finite("rolling_shutter_map readout_s", readout_s)
        su = -self.fx * w[1] * tr / self.height
        sv = self.fy * w[0] * tr / self.height
        v_mid = self.height / 2.0
        return np.array([[1.0, su, -su * v_mid], [0.0, 1.0 + sv, -sv * v_mid], [0.0, 0.0, 1.0]])

    def undistortion_maps(self) -> tuple[NDArray[np.int16], NDArray[np.uint16]]:
        """Fixed-point remap tables (``cv2.remap``) from an observed image to the ideal pinhole image
        with the same K and size. Compute once and keep them (the tracker does)."""
        return cv2.initUndistortRectifyMap(self.K, self.distortion, None, self.K, self.size, cv2.CV_16SC2)

    def contains(self, pixels: Any, *, margin: float = 0.0) -> NDArray[np.bool_]:
        """(N,) True for pixels inside the image, ``margin`` px away from the border."""
        p = check_points2d("pixels", pixels)
        return (
            (p[:, 0] >= -0.5 + margin)
            & (p[:, 0] <= self.width - 0.5 - margin)
            & (p[:, 1] >= -0.5 + margin)
            & (p[:, 1] <= self.height - 0.5 - margin)
        )
