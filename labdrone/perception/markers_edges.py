"""Sub-pixel marker corners as intersections of the marker's four edge lines.

ArUco's sub-pixel refinement (``CORNER_REFINE_SUBPIX``, ``cv2.cornerSubPix``) is made for the
saddle points of a chessboard; at the L-shaped corner of a marker's black border, blurred by the
optics (and, in the simulator, by texture filtering), it is pulled into the black square: on the
simulator's frames by 0.2 px (50 px markers) to 0.35 px (15-25 px markers) along each axis,
systematically, which at 9 m is 2 cm of range. A straight edge under a symmetric blur keeps its
50 % grey-level crossing where the edge is, so here each side of the marker is located by that
crossing at a few points along it, a line is fitted through them, and the corners are the
intersections of neighbouring lines (the edge-based corner of e.g. the ARToolKit/AprilTag family;
E. Olson, "AprilTag: A robust and flexible visual fiducial system", ICRA 2011, fits lines to the
quad's edges for the same reason).

For each side, at ``samples`` points spread over its middle part (away from the corners, where
the neighbouring side's edge would enter the profile), the grey levels are read (bilinear,
``cv2.remap``) along the outward normal from half a bit cell inside the border (the black border
is one cell wide) to half a cell outside (the white quiet zone is at least one cell); the dark and
light levels are the profile's ends, the crossing of their mean is interpolated linearly between
samples. A sample with too little contrast (an occluder, a corrupted slice) is dropped; a side
with fewer than three samples left keeps the detector's corners for that marker. The crossing
points can be undistorted before the line fit (a straight edge is straight in the ideal image, not
in a distorted one); the corners are then ideal pinhole pixels.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["refine_marker_corners"]

_PROFILE_STEPS = 9  # grey-level samples across an edge (over one bit cell)


def refine_marker_corners(gray: NDArray[np.uint8], corners_px: NDArray[np.float64], *, cells: int,
                          samples: int = 6, min_contrast: float = 16.0,
                          undistort: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
                          ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Corners of detected markers from their edge lines (module docstring).

    Parameters
    ----------
    gray : ndarray (H, W) uint8
        The image the markers were detected in.
    corners_px : ndarray (n, 4, 2)
        The detector's corners (px), ArUco order (the marker's top-left, top-right, bottom-right,
        bottom-left).
    cells : int
        Bit cells across a marker, black border included (a 4x4 dictionary: 6).
    samples : int
        Crossing points per side.
    min_contrast : float
        Least difference of the light and dark levels of a profile (grey levels).
    undistort : callable, optional
        ``(m, 2) observed px -> (m, 2) ideal px``, applied to the crossing points before the
        line fit; the result is then in ideal pixels.

    Returns
    -------
    corners : ndarray (n, 4, 2)
        Refined corners; for a marker not refined, the detector's (undistorted if asked).
    refined : ndarray (n,) bool
        Which markers were refined.
    """
    c = np.asarray(corners_px, dtype=float).reshape(-1, 4, 2)
    n = len(c)
    if n == 0:
        return c.copy(), np.zeros(0, bool)
    start = c  # (n, 4, 2): side k runs from corner k to corner k+1
    end = np.roll(c, -1, axis=1)
    along = end - start
    length = np.linalg.norm(along, axis=2, keepdims=True)  # (n, 4, 1)
    d = along / np.maximum(length, 1e-9)
    # outward normal: (d_y, -d_x) for corners clockwise on screen (y down), flipped otherwise
    area2 = np.sum(c[:, :, 0] * end[:, :, 1] - end[:, :, 0] * c[:, :, 1], axis=1)  # > 0: clockwise on screen
    orient = np.where(area2 > 0.0, 1.0, -1.0)[:, None, None]
    normal = np.stack([d[:, :, 1], -d[:, :, 0]], axis=2) * orient
    cell = length / cells  # (n, 4, 1) px per bit cell along each side
    t = np.linspace(0.2, 0.8, samples)  # fractions along the side, clear of the corners
    centres = start[:, :, None, :] + t[None, None, :, None] * along[:, :, None, :]  # (n, 4, s, 2)
    s = np.linspace(-0.5, 0.5, _PROFILE_STEPS)  # in cells, along the outward normal
    offsets = s[None, None, None, :, None] * cell[:, :, :, None, None] * normal[:, :, None, None, :]
    pts = centres[:, :, :, None, :] + offsets  # (n, 4, s, p, 2)
    flat = pts.reshape(1, -1, 2).astype(np.float32)
    values = cv2.remap(gray, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(float)
    prof = values.reshape(n, 4, samples, _PROFILE_STEPS)
    dark = prof[..., :2].mean(axis=-1)
    light = prof[..., -2:].mean(axis=-1)
    mid = 0.5 * (dark + light)
    # first step where the profile rises through the mid level; linear between the two samples
    above = prof >= mid[..., None]
    first = np.argmax(above, axis=-1)  # (n, 4, s)
    k = np.clip(first, 1, _PROFILE_STEPS - 1)
    lo = np.take_along_axis(prof, (k - 1)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(prof, k[..., None], axis=-1)[..., 0]
    frac = np.where(hi > lo, (mid - lo) / np.maximum(hi - lo, 1e-9), 0.5)
    s_cross = (s[k - 1] + frac * (s[k] - s[k - 1]))  # cells
    valid = (light - dark >= min_contrast) & (first >= 1) & above[..., -1] & ~above[..., 0]
    inside = (pts[..., 0].min(axis=-1) >= 0) & (pts[..., 1].min(axis=-1) >= 0) \
        & (pts[..., 0].max(axis=-1) <= gray.shape[1] - 1) & (pts[..., 1].max(axis=-1) <= gray.shape[0] - 1)
    valid &= inside
    crossing = centres + (s_cross[..., None] * cell[:, :, None, :]) * normal[:, :, None, :]  # (n, 4, s, 2)
    if undistort is not None:
        crossing = np.asarray(undistort(crossing.reshape(-1, 2)), dtype=float).reshape(crossing.shape)
        fallback = np.asarray(undistort(c.reshape(-1, 2)), dtype=float).reshape(c.shape)
    else:
        fallback = c.copy()
    # total-least-squares line per side: centroid and principal direction of its valid points
    w = valid.astype(float)[..., None]
    count = w.sum(axis=2)  # (n, 4, 1)
    centroid = (crossing * w).sum(axis=2) / np.maximum(count, 1.0)
    q = (crossing - centroid[:, :, None, :]) * w
    sxx = (q[..., 0] ** 2).sum(axis=2)
    syy = (q[..., 1] ** 2).sum(axis=2)
    sxy = (q[..., 0] * q[..., 1]).sum(axis=2)
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    direction = np.stack([np.cos(angle), np.sin(angle)], axis=2)  # (n, 4, 2)
    # corner k is where side k-1 (from corner k-1 to k) meets side k
    p1, d1 = np.roll(centroid, 1, axis=1), np.roll(direction, 1, axis=1)
    p2, d2 = centroid, direction
    det = d1[..., 0] * (-d2[..., 1]) - d1[..., 1] * (-d2[..., 0])
    rhs = p2 - p1
    a = (rhs[..., 0] * (-d2[..., 1]) - rhs[..., 1] * (-d2[..., 0])) / np.where(np.abs(det) > 1e-9, det, 1.0)
    corners = p1 + a[..., None] * d1
    ok_side = count[..., 0] >= 3
    refined = ok_side.all(axis=1) & (np.abs(det) > 0.2).all(axis=1)  # neighbouring sides far from parallel
    # a refinement that moved a corner by more than a cell is not the edge we were shown
    shift = np.linalg.norm(corners - fallback, axis=2)
    refined &= (shift <= cell[..., 0]).all(axis=1)
    out = np.where(refined[:, None, None], corners, fallback)
    return out, refined
