"""`SimSlamSensor`: a *sensor model* of a monocular SLAM system (PTAM in the thesis), simulation only.

It runs no vision. It takes the true front-camera pose of each video frame and reports it the way
PTAM would: in its own map frame, up to an unknown scale, with noise and slow drift, losing
tracking when the view is featureless or the drone yaws fast, and re-initialising a new map
(new scale, new origin) after a long loss. Its output is `labdrone.drone.types.VisualPose`, with
the frame's capture time: the video delay is already in it.

Map frame (thesis §3.4.3, ``x_world = offset + x_map / lam`` in the estimator's terms)::

    p_map = s * Rz(yaw_m) (p_world - p0) + o + drift        (s: map units per metre)
    camera_to_map = Rz(yaw_m) camera_to_world[:3, :3] (with a small noise rotation)

The first map uses the configured ``scale``, ``yaw_deg`` and ``offset`` (p0 = 0); a re-initialised
map draws s log-uniformly in ``reinit_scale_range``, a new yaw and p0 = the camera position at
re-initialisation (PTAM starts its map where it initialises). ``drift`` is a random walk whose
std grows as the square root of the distance travelled (``drift_per_m`` m after 1 m).

Loss conditions, judged on a thumbnail of what the front camera sees: the share of 8x8 blocks
whose grey-level std is below ``min_contrast`` exceeds ``featureless_fraction`` (a plain door,
a bench side filling the view), or |yaw rate| > ``lost_yaw_rate_deg_s``, or the planar
instrument covers more than ``planar_lost_share`` of the image. Tracking resumes after
``relocalise_s`` of good conditions; if the loss lasted longer than ``reinit_after_s`` a new map
is started and ``map_id`` increases.

Near a planar instrument (thesis §3.4.5: PTAM "will not be able to detect map points" when the
object "occupies the majority of the image pixels"; §3.8.3, Figs. 3.31-3.33: it "drifts and gives
bad estimate when the drone is close to the object" and "loses tracking as soon as the drone
approaches"), the caller gives the share of the image the instrument panels cover
(``planar_share``). Between ``planar_onset_share`` and ``planar_lost_share`` the degradation
``d`` rises linearly from 0 to 1: the pose noise is multiplied by ``1 + planar_noise_gain d``, an
extra drift of ``planar_drift_gain d`` times ``drift_per_m`` accumulates with the distance flown,
and jumps (a step of std ``planar_jump_m`` per axis: PTAM re-fitting its pose to a few wrong
points) come at ``planar_jump_rate_hz d`` per second. That extra offset is the pose's, not the
map's: it stays while the view is degraded and is gone once the view is clear (``d = 0``) or
tracking is re-localised, as PTAM's pose is right again once it sees its map points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import VisualPose
from labdrone.geometry import rot_z

from .config import SlamSensorConfig

__all__ = ["SOURCE_NAME", "SlamMap", "SimSlamSensor"]

SOURCE_NAME = "sim_slam_sensor"
_BLOCK = 8


@dataclass(frozen=True, eq=False)
class SlamMap:
    """One map of the sensor model: its true relation to the world (ground truth for tests)."""

    map_id: int
    scale: float  # map units per metre
    yaw: float  # rad, rotation of the map about world z
    origin_world: NDArray[np.float64]  # p0 (3,), m
    offset_map: NDArray[np.float64]  # o (3,), map units
    t_start: float

    def world_to_map_point(self, p_world: NDArray[np.float64], drift_map: NDArray[np.float64]) -> NDArray[np.float64]:
        """p_map (3,) of a world point (3,) (m), given the accumulated drift (map units)."""
        return self.scale * (rot_z(self.yaw) @ (np.asarray(p_world) - self.origin_world)) + self.offset_map + drift_map


class SimSlamSensor:
    """The simulated SLAM sensor model.

    Parameters
    ----------
    config : SlamSensorConfig
    rng : numpy.random.Generator
        Its own random stream.
    """

    def __init__(self, config: SlamSensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.map = SlamMap(0, config.scale, math.radians(config.yaw_deg), np.zeros(3),
                           np.array(config.offset, dtype=float), 0.0)
        self.maps: list[SlamMap] = [self.map]
        self._drift = np.zeros(3)
        self._last_position: NDArray[np.float64] | None = None
        self.tracking = False
        self._good_since: float | None = None
        self._lost_since: float | None = 0.0
        self._last_good: VisualPose | None = None
        self._t_last: float | None = None
        self.jumps = 0  # pose jumps near a planar instrument (see the module docstring)
        self._near = np.zeros(3)  # the degraded pose's extra offset near a planar instrument (map units)

    @staticmethod
    def featureless_share(thumbnail: NDArray[np.uint8], min_contrast: float) -> float:
        """Share (0..1) of 8x8 blocks of ``thumbnail`` whose grey-level std is below ``min_contrast``."""
        h, w = thumbnail.shape
        hb, wb = h // _BLOCK, w // _BLOCK
        blocks = thumbnail[:hb * _BLOCK, :wb * _BLOCK].astype(np.float32).reshape(hb, _BLOCK, wb, _BLOCK)
        std = blocks.std(axis=(1, 3))
        return float(np.mean(std < min_contrast))

    def degradation(self, planar_share: float) -> float:
        """0..1: how far ``planar_share`` (image share of the planar instrument) is from
        ``planar_onset_share`` (0) to ``planar_lost_share`` (1)."""
        lo, hi = self.config.planar_onset_share, self.config.planar_lost_share
        if planar_share <= lo:
            return 0.0
        return 1.0 if hi <= lo else min(1.0, (planar_share - lo) / (hi - lo))

    def observe(self, t_capture: float, camera_to_world: NDArray[np.float64], *, yaw_rate: float,
                thumbnail: NDArray[np.uint8] | None, planar_share: float = 0.0) -> VisualPose:
        """Process one front-camera frame exposed at ``t_capture`` (s) and report a pose.

        ``thumbnail`` is a small grayscale render of the view (None when no front image exists,
        e.g. the bottom camera streams: tracking is then lost). ``planar_share`` (0..1) is the
        share of the image the planar instrument panels cover (the degradation near them).
        """
        cfg = self.config
        d = self.degradation(planar_share)
        p_world = np.asarray(camera_to_world, dtype=float)[:3, 3]
        if self._last_position is not None:
            moved = float(np.linalg.norm(p_world - self._last_position))
            if moved > 0.0:  # random walk in distance: std drift_per_m after 1 m, sqrt growth
                self._drift += cfg.drift_per_m * math.sqrt(moved) * self._rng.standard_normal(3) * self.map.scale
                if d > 0.0 and self.tracking:  # the degraded pose's own drift (module docstring)
                    self._near += (cfg.planar_drift_gain * d * cfg.drift_per_m * math.sqrt(moved)
                                   * self._rng.standard_normal(3) * self.map.scale)
        dt = 0.0 if self._t_last is None else max(0.0, t_capture - self._t_last)
        self._t_last = t_capture
        if d > 0.0 and self.tracking and cfg.planar_jump_m > 0.0 and \
                self._rng.random() < cfg.planar_jump_rate_hz * d * dt:
            self._near += cfg.planar_jump_m * self._rng.standard_normal(3) * self.map.scale
            self.jumps += 1
        if d == 0.0 or not self.tracking:
            self._near = np.zeros(3)
        self._last_position = p_world.copy()

        featureless = 1.0 if thumbnail is None else self.featureless_share(thumbnail, cfg.min_contrast)
        good = (featureless <= cfg.featureless_fraction and abs(math.degrees(yaw_rate)) <= cfg.lost_yaw_rate_deg_s
                and not planar_share > cfg.planar_lost_share)
        quality = max(0.0, 1.0 - featureless / cfg.featureless_fraction) if good else 0.0

        if self.tracking and not good:
            self.tracking = False
            self._lost_since = t_capture
            self._good_since = None
        elif not self.tracking:
            if good:
                self._good_since = t_capture if self._good_since is None else self._good_since
                if t_capture - self._good_since >= cfg.relocalise_s:
                    lost_since = self._lost_since if self._lost_since is not None else self._good_since
                    if self._last_good is not None and self._good_since - lost_since > cfg.reinit_after_s:
                        self._reinitialise(t_capture, p_world)
                    self.tracking = True
                    self._lost_since = None
            else:
                self._good_since = None

        if not self.tracking:
            last = self._last_good
            return VisualPose(
                t_capture=t_capture,
                position_map=np.zeros(3) if last is None else last.position_map.copy(),
                camera_to_map=np.eye(3) if last is None else last.camera_to_map.copy(),
                tracking=False, quality=0.0, source=SOURCE_NAME, map_id=self.map.map_id,
            )
        n = self._rng.standard_normal(6)
        m = self.map
        gain = 1.0 + cfg.planar_noise_gain * d
        p_map = m.world_to_map_point(p_world + gain * cfg.position_noise_m * n[:3], self._drift + self._near)
        noise_rot = cv2.Rodrigues(gain * math.radians(cfg.angle_noise_deg) * n[3:6])[0]
        r_map = rot_z(m.yaw) @ np.asarray(camera_to_world, dtype=float)[:3, :3] @ noise_rot
        pose = VisualPose(t_capture=t_capture, position_map=p_map, camera_to_map=r_map, tracking=True,
                          quality=quality, source=SOURCE_NAME, map_id=m.map_id)
        self._last_good = pose
        return pose

    def _reinitialise(self, t: float, p_world: NDArray[np.float64]) -> None:
        lo, hi = self.config.reinit_scale_range
        scale = float(math.exp(self._rng.uniform(math.log(lo), math.log(hi))))
        yaw = float(self._rng.uniform(-math.pi, math.pi))
        self.map = SlamMap(len(self.maps), scale, yaw, p_world.copy(), np.zeros(3), t)
        self.maps.append(self.map)
        self._drift = np.zeros(3)
