"""Finding the lab's ArUco markers in a frame, corners to sub-pixel from their edge lines.

``cv2.aruco.ArucoDetector.detectMarkers`` (S. Garrido-Jurado et al., "Automatic generation and
detection of highly reliable fiducial markers under occlusion", Pattern Recognition 47(6), 2014;
OpenCV's "Detection of ArUco Markers" tutorial) runs once per dictionary the lab's boards use;
markers whose ids no board lists are left out, so a board of another dictionary or id range is
invisible to the localiser. The detector's own corner refinement is off: the corners come from
the markers' edge lines (`labdrone.perception.markers_edges`), fitted in the ideal (undistorted)
image when the camera has a lens distortion.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel
from labdrone.perception.markers_edges import refine_marker_corners
from labdrone.perception.template import to_gray

__all__ = ["MarkerDetection", "detector_parameters", "detect_markers"]


@dataclass(frozen=True, eq=False)
class MarkerDetection:
    """The lab's markers found in one image.

    Attributes
    ----------
    ids : ndarray (n,) int
        Marker ids, each a marker of one of the lab's boards.
    corners_px : ndarray (n, 4, 2)
        Observed corners (px, distorted as in the image), ArUco order.
    boards : tuple of str
        Name of the board of each marker.
    ideal_px : ndarray (n, 4, 2)
        The same corners undistorted (ideal pinhole px of the camera's K).
    """

    ids: NDArray[np.int32]
    corners_px: NDArray[np.float64] = field(repr=False)
    boards: tuple[str, ...]
    ideal_px: NDArray[np.float64] = field(repr=False)


def detector_parameters() -> cv2.aruco.DetectorParameters:
    """The detector options (OpenCV's defaults but for the three below, each with its reason)."""
    p = cv2.aruco.DetectorParameters()
    # One adaptive-threshold window instead of OpenCV's three (3, 13, 23 px): a marker is found
    # by its black border's outline, which a 7 px window keeps at every size we see (4-40 px bit
    # cells), and the textured walls' contours were most of the cost (12.8 -> 4.6 ms a frame).
    p.adaptiveThreshWinSizeMin = 7
    p.adaptiveThreshWinSizeMax = 7
    # Candidates shorter than 45 px around (an 11 px marker) are too small to decode reliably or
    # to help the pose; dropping them early halves the rest (4.6 -> 1.7 ms).
    p.minMarkerPerimeterRate = 0.07
    # the corners are refined from the edge lines (markers_edges): cornerSubPix's L-corner bias
    # is what that removes, and the refinement starts as well from the contour's corners
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return p


def detect_markers(image: Any, detectors: Sequence[tuple[cv2.aruco.ArucoDetector, dict[int, str]]],
                   *, camera: CameraModel | None = None) -> MarkerDetection:
    """The markers of ``detectors`` (pairs of a detector and its known ``id -> board name``) in
    ``image`` (grayscale or BGR uint8), corners refined from the edge lines
    (`refine_marker_corners`); unknown ids are left out. With ``camera`` the corners are also
    given undistorted (`MarkerDetection.ideal_px`)."""
    gray = to_gray(image)
    undistort = camera.undistort_points if camera is not None and camera.has_distortion else None
    ids_out: list[int] = []
    corners_out: list[NDArray[np.float64]] = []
    boards: list[str] = []
    for detector, known in detectors:
        corners, ids, _ = detector.detectMarkers(gray)
        if ids is None:
            continue
        cells = int(detector.getDictionary().markerSize) + 2
        mine = [(c, int(i)) for c, i in zip(corners, ids.ravel()) if int(i) in known]
        if not mine:
            continue
        raw = np.stack([np.asarray(c, dtype=float).reshape(4, 2) for c, _ in mine])
        # a straight edge is straight in the ideal image: the lines are fitted there
        refined, _ = refine_marker_corners(gray, raw, cells=cells, undistort=undistort)
        for c, (_, i) in zip(refined, mine):
            ids_out.append(i)
            corners_out.append(c)
            boards.append(known[i])
    if not ids_out:
        return MarkerDetection(np.zeros(0, np.int32), np.zeros((0, 4, 2)), (), np.zeros((0, 4, 2)))
    ideal = np.stack(corners_out)
    observed = ideal if undistort is None else camera.distort_points(ideal.reshape(-1, 2)).reshape(ideal.shape)
    return MarkerDetection(np.array(ids_out, np.int32), observed, tuple(boards), ideal)
