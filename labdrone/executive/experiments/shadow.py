"""A shadow estimator: a second `Estimator` fed, in the same flight, the measurements the mission's
own estimator receives, but with other options; it never flies the drone.

Two experiments use it, both in one run beside the flying estimator:

- ``z-kick``: the thesis' altitude rule (`AltitudeObserver.thesis_rule`: every ultrasound jump is a
  floor step) fed everything the mission's estimator is fed, while LabDrone's rule flies;
- ``slam-vs-homography``: the SLAM source alone (thesis §3.8.3 replayed the recorded flight
  offline through the approach of [15], PTAM only): every SLAM pose the drone delivers (tracked or
  lost), navdata and commands, no homography; while the mission hands over to the homography.

`ShadowEstimator.hook` is a `fly_mission` before-tick hook factory: it wraps the mission
estimator's input methods (and, SLAM-only, the drone's ``poll_visual_poses``) so that each
measurement reaches both, and keeps the shadow's state once per tick (after the mission's
before-tick, so the tick's navdata is in).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labdrone.drone.types import CameraId
from labdrone.estimation import AltitudeObserver, Estimator, PredictionParams

__all__ = ["ShadowEstimator"]


class ShadowEstimator:
    """The shadow of a mission's estimator.

    Parameters (keyword-only)
    ----------
    altitude : AltitudeObserver or None
        Its floor-step / kick logic (None: the default, LabDrone's).
    slam_only : bool
        Feed every SLAM pose and no object pose (the SLAM source alone), instead of exactly what
        the mission's estimator is fed.
    """

    def __init__(self, *, altitude: AltitudeObserver | None = None, slam_only: bool = False) -> None:
        self.altitude = altitude
        self.slam_only = slam_only
        self.estimator: Estimator | None = None
        self.rows: list[tuple[float, ...]] = []  # t, x, y, z, roll, pitch, yaw, tracking (1: a pose source corrects it)
        self.sources: list[str] = []

    def _build(self, mission: Any) -> Estimator:
        lab = mission.lab
        own = mission.estimator
        return Estimator(params=PredictionParams.for_firmware(lab.firmware),
                         front_camera_to_body=mission.camera_to_body[CameraId.FRONT],
                         bottom_camera_to_body=mission.camera_to_body[CameraId.BOTTOM],
                         known_map_scale=own.known_map_scale, altitude=self.altitude, config=own.config)

    def hook(self, session: Any):
        """Install the tee on ``session``'s mission and drone; returns the per-tick hook."""
        mission = session.services.mission
        drone = session.services.drone
        shadow = self.estimator = self._build(mission)
        own = mission.estimator
        tee = ["add_navdata", "add_command"] if self.slam_only else \
            ["add_navdata", "add_command", "add_visual_pose", "add_object_pose"]
        for name in tee:
            original, copy = getattr(own, name), getattr(shadow, name)

            def both(*args: Any, _original=original, _copy=copy, **kw: Any) -> Any:
                _copy(*args, **kw)
                return _original(*args, **kw)
            setattr(own, name, both)
        if self.slam_only:
            poll = drone.poll_visual_poses

            def poll_and_copy() -> list:
                poses = poll()
                for pose in poses:
                    shadow.add_visual_pose(pose)
                return poses
            drone.poll_visual_poses = poll_and_copy

        def tick(t: float) -> None:
            s = shadow.state()
            self.rows.append((t, *(float(v) for v in s.x[[0, 1, 2, 6, 7, 8]]), float(shadow.active_source != "none")))
            self.sources.append(shadow.active_source)
        return tick

    def table(self) -> np.ndarray:
        """(K, 8) array of the per-tick rows (t, x, y, z, roll, pitch, yaw, tracking)."""
        return np.array(self.rows, dtype=float).reshape(-1, 8)

    def save(self, path: str, label: str) -> None:
        """Write the rows to ``path`` (``shadow.npz`` in a flight record, drawn by ``labdrone report``)."""
        rows = self.table()
        np.savez_compressed(path, t=rows[:, 0], x=rows[:, 1], y=rows[:, 2], z=rows[:, 3], roll=rows[:, 4],
                            pitch=rows[:, 5], yaw=rows[:, 6], tracking=rows[:, 7],
                            source=np.array(self.sources, dtype=str), label=np.array(label))
