"""The marker-board world source of a lab: one `MarkerLocaliser` per camera that can see boards.

Built from the lab description (`MarkerWorldSource.from_lab`): the front camera reads the boards on
the walls and the ceiling, the bottom camera those on the floor (a camera with none to read gets no
localiser, so its frames cost nothing). The executive hands it every camera frame it takes, with
the estimate at the frame's capture time (`labdrone.estimation.history.PoseHistory`): the body pose
(the prior that resolves a single board's planar ambiguity and checks the fit's roll and pitch)
and the body's angular rate (the rolling shutter). It answers with a `MarkerFix`, which the
estimator takes as a metric world pose at the frame's capture time (`labdrone.perception.markers`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Frame
from labdrone.geometry import Mat4
from labdrone.perception.camera import CameraModel
from labdrone.perception.markers import MarkerFix, MarkerLocaliser, MarkerParams

__all__ = ["MarkerWorldSource"]

_MOUNTS_SEEN = {CameraId.FRONT: ("wall", "ceiling"), CameraId.BOTTOM: ("floor",)}


class MarkerWorldSource:
    """The lab's marker localisers by camera.

    Parameters
    ----------
    localisers : dict
        ``CameraId -> MarkerLocaliser``; at least one.
    """

    def __init__(self, localisers: dict[CameraId, MarkerLocaliser]) -> None:
        if not localisers:
            raise ValueError("MarkerWorldSource: expected a localiser for at least one camera; got none")
        self.localisers = dict(localisers)
        self.fixes = 0
        self.misses = 0

    @classmethod
    def from_lab(cls, lab: Any, *, simulated: bool) -> "MarkerWorldSource | None":
        """The source of ``lab`` (a `labdrone.lab.LabConfig`), None when it has no boards.

        ``simulated``: the frames come from the simulator (its cameras render pinhole unless
        ``render_distortion``; its corner noise and rolling shutter, `MarkerParams.for_camera`);
        otherwise from a real camera (the calibrated distortion in the images).
        """
        boards = tuple(getattr(lab, "markers", ()))
        if not boards:
            return None
        localisers = {}
        for camera_id, mounts in _MOUNTS_SEEN.items():
            seen = [b for b in boards if b.mount in mounts]
            if not seen:
                continue
            cfg = lab.front_camera if camera_id == CameraId.FRONT else lab.bottom_camera
            model = CameraModel.from_config(cfg, images_are_pinhole=None if simulated else False)
            params = MarkerParams.for_camera(cfg, video=lab.sim.video if simulated and lab.sim is not None else None)
            localisers[camera_id] = MarkerLocaliser(seen, model, cfg.camera_to_body, params=params)
        return cls(localisers) if localisers else None

    @property
    def cameras(self) -> tuple[CameraId, ...]:
        """The cameras with boards to read."""
        return tuple(self.localisers)

    def localise(self, frame: Frame, *, prior_body_to_world: Mat4 | None = None,
                 body_rate_rad_s: NDArray[np.float64] | None = None) -> MarkerFix | None:
        """The fix of ``frame``, or None when its camera has no boards to read.

        Parameters
        ----------
        frame : Frame
        prior_body_to_world : ndarray (4, 4), optional
            The body pose estimated at ``frame.t_capture``.
        body_rate_rad_s : ndarray (3,), optional
            The body's angular rate then (rad/s, body frame).
        """
        loc = self.localisers.get(frame.camera)
        if loc is None:
            return None
        rate = None
        if body_rate_rad_s is not None:
            rate = loc.camera_to_body[:3, :3].T @ np.asarray(body_rate_rad_s, dtype=float)
        fix = loc.localise(frame.image, t_capture=frame.t_capture, prior_body_to_world=prior_body_to_world,
                           camera_rate_rad_s=rate)
        if fix.found:
            self.fixes += 1
        else:
            self.misses += 1
        return fix
