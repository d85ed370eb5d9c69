"""Setpoints: a body pose (x, y, z, yaw) in the world, given directly or relative to a landmark.

A landmark (instrument panel, landing pad, the teacher's face) is known by its ``object_to_world``
transform. Its frame follows the homography pose of thesis §3.7.1: origin at the centre of the
plane, x right and y down as seen by a viewer in front of it, z = x × y pointing *into* the
plane, away from that viewer (the only right-handed choice with x right and y down). A camera
facing the plane squarely, centred, at distance d therefore has ``camera_to_object`` = identity
rotation and centre (0, 0, -d) in the object frame: `fronto_parallel_camera_to_object`.

The drone can hold x, y, z and yaw only; it hovers level (roll = pitch = 0). `landmark_setpoint`
therefore keeps the desired camera *centre* exactly and the heading of the desired view, drops the
tilt the drone cannot hold (reported as ``dropped_tilt``), and places the body centre through the
camera's extrinsic ``camera_to_body`` (front camera 0.2 m ahead of the body centre; bottom camera
under it, looking down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.autopilot.checks import check_finite
from labdrone.geometry import (
    Mat4,
    Vec3,
    concat,
    invert_transform,
    make_transform,
    rot_x,
    rot_z,
    rotation_angle,
    wrap_angle,
)

__all__ = [
    "Setpoint",
    "LandmarkSetpoint",
    "fronto_parallel_camera_to_object",
    "landmark_setpoint",
    "check_transform",
]


def check_transform(name: str, transform: NDArray[np.float64]) -> Mat4:
    """``transform`` as a (4, 4) float rigid transform, or ``ValueError`` saying what is wrong."""
    t = np.asarray(transform, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) homogeneous transform; got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} must be finite; got {t!r}")
    r = t[:3, :3]
    if float(np.abs(r.T @ r - np.eye(3)).max()) > 1e-6 or np.linalg.det(r) < 0.0:
        raise ValueError(f"{name}'s rotation part must be orthonormal with det +1; got {r!r}")
    if float(np.abs(t[3] - (0.0, 0.0, 0.0, 1.0)).max()) > 1e-9:
        raise ValueError(f"{name}'s last row must be (0, 0, 0, 1); got {t[3]!r}")
    return t


@dataclass(frozen=True)
class Setpoint:
    """A target body pose in the world frame.

    Attributes
    ----------
    x, y, z : float
        Body-centre position (m, world: x forward at start, y left, z up).
    yaw : float
        Heading (rad, positive = turned left), wrapped into [-pi, pi) on construction, so any
        target angle (e.g. 190 deg) is reachable.
    """

    x: float
    y: float
    z: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z", "yaw"):
            object.__setattr__(self, name, check_finite(f"Setpoint.{name}", getattr(self, name)))
        object.__setattr__(self, "yaw", float(wrap_angle(self.yaw)))

    @property
    def position(self) -> Vec3:
        """(3,) m, world."""
        return np.array([self.x, self.y, self.z])

    @classmethod
    def from_position(cls, position: Vec3, yaw: float = 0.0) -> "Setpoint":
        """From a (3,) world position (m) and a yaw (rad)."""
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,):
            raise ValueError(f"Setpoint position must have shape (3,); got {p.shape}")
        return cls(float(p[0]), float(p[1]), float(p[2]), float(yaw))

    def body_to_world(self) -> Mat4:
        """The level body pose this setpoint asks for, as a 4x4 ``body_to_world``."""
        return make_transform(rot_z(self.yaw), self.position)


@dataclass(frozen=True)
class LandmarkSetpoint:
    """What `landmark_setpoint` computed.

    Attributes
    ----------
    setpoint : Setpoint
        The body setpoint in the world.
    camera_to_world : ndarray (4, 4)
        The camera pose the setpoint realises (level body): its centre equals the desired one.
    dropped_tilt : float
        Angle (rad) between the desired camera orientation and the realised one: the roll/pitch
        of the desired view that a level hover cannot give.
    """

    setpoint: Setpoint
    camera_to_world: Mat4
    dropped_tilt: float


def fronto_parallel_camera_to_object(
    distance: float,
    *,
    right: float = 0.0,
    down: float = 0.0,
    roll_about_axis: float = 0.0,
    z_towards_viewer: bool = False,
) -> Mat4:
    """Desired ``camera_to_object`` looking squarely at a plane landmark from ``distance`` m.

    Parameters
    ----------
    distance : float
        Stand-off along the plane's normal, on the viewer's side (m, > 0).
    right, down : float
        Offset of the camera centre from the plane's centre, in the plane's x (right) and y (down)
        axes (m); 0, 0 centres the landmark in the image.
    roll_about_axis : float
        Rotation of the camera about its optical axis (rad, right-handed about the axis); for the
        bottom camera over the pad this picks the heading: the axis points down, so a positive
        angle turns the drone clockwise seen from above (yaw decreases).
    z_towards_viewer : bool
        For a landmark frame with x right, y *up* and z pointing out towards the viewer (common
        for head-pose models) instead of the planar-target convention of this module: the same
        view, expressed in that frame (rotated by pi about x).
    """
    d = check_finite("distance", distance)
    if d <= 0.0:
        raise ValueError(f"distance must be > 0 m (the camera in front of the plane); got {distance!r}")
    view = make_transform(rot_z(check_finite("roll_about_axis", roll_about_axis)),
                          np.array([check_finite("right", right), check_finite("down", down), -d]))
    if z_towards_viewer:
        # planar-convention frame -> (x right, y up, z out) frame: rotate by pi about x
        flip = make_transform(rot_x(math.pi), np.zeros(3))
        view = concat(view, flip)
    return view


def landmark_setpoint(
    object_to_world: Mat4, camera_to_object: Mat4, camera_to_body: Mat4, *, max_tilt: float = math.radians(30.0)
) -> LandmarkSetpoint:
    """The body setpoint that puts the camera at ``camera_to_object`` relative to a landmark.

    Parameters
    ----------
    object_to_world : ndarray (4, 4)
        The landmark's stored pose (object frame, module docstring).
    camera_to_object : ndarray (4, 4)
        The desired camera pose relative to the landmark (OpenCV camera axes).
    camera_to_body : ndarray (4, 4)
        The camera's extrinsic (``labdrone.geometry.camera_to_body``).
    max_tilt : float
        Largest dropped tilt (rad) accepted; a desired view needing more (e.g. a front camera
        asked to look straight down) raises ``ValueError`` rather than giving a surprising pose.

    Returns
    -------
    LandmarkSetpoint
        The setpoint keeps the desired camera centre exactly and the heading of the desired body
        x axis projected on the horizontal plane.
    """
    object_to_world = check_transform("object_to_world", object_to_world)
    camera_to_object = check_transform("camera_to_object", camera_to_object)
    camera_to_body = check_transform("camera_to_body", camera_to_body)
    camera_to_world = concat(camera_to_object, object_to_world)
    body_to_world_desired = concat(invert_transform(camera_to_body), camera_to_world)
    forward_world = body_to_world_desired[:3, 0]
    horizontal = math.hypot(forward_world[0], forward_world[1])
    if horizontal < 1e-6:
        raise ValueError(
            "landmark_setpoint: the desired view puts the body x axis vertical, so it has no heading; "
            f"body x axis in the world = {forward_world!r}"
        )
    yaw = math.atan2(forward_world[1], forward_world[0])
    # Level body with that yaw, positioned so that the camera centre is where it was asked.
    level = rot_z(yaw)
    p_cam_world = camera_to_world[:3, 3]
    p_body_world = p_cam_world - level @ camera_to_body[:3, 3]
    setpoint = Setpoint.from_position(p_body_world, yaw)
    realised = concat(camera_to_body, setpoint.body_to_world())
    dropped = rotation_angle(realised[:3, :3].T @ camera_to_world[:3, :3])
    if dropped > max_tilt:
        raise ValueError(
            f"landmark_setpoint: the desired view needs {math.degrees(dropped):.1f} deg of roll/pitch, "
            f"more than max_tilt = {math.degrees(max_tilt):.1f} deg that a level hover may drop"
        )
    return LandmarkSetpoint(setpoint=setpoint, camera_to_world=realised, dropped_tilt=dropped)
