"""3D face models for head pose: CANDIDE-3 (thesis §4.4.1) and the 68-landmark mean shape.

Head frame H (both models, all of this package): origin at the midpoint of the two outer eye
corners (dlib 36 and 45), x towards the subject's left (image right when the face looks at the
camera), y down (chin side), z into the head (away from a camera the face looks at). A face looking
straight along a camera's optical axis thus has ``head_to_camera`` rotation = identity, the same
convention as the planar objects of `labdrone.perception.homography_pose`. Units: metres.

- `load_candide3` parses the CANDIDE-3 ``.wfm`` file (J. Ahlberg, LiTH-ISY-R-2326, 2001): vertices
  (y up, z towards the viewer, no unit), triangles, animation units and shape units. In eq. 4.1,
  ``g = G + S tau_s + A tau_a``; G is `CandideModel.vertices`, the columns of S and A are the
  displacement fields of `CandideModel.shape_units` and `CandideModel.animation_units`.
- `load_mean68` reads the mean 3D shape of the 68 iBUG/dlib landmarks (``face_model_68.txt``).
- `DLIB_TO_CANDIDE` is the 46-pair correspondence dlib landmark -> CANDIDE-3 vertex (the count of
  the thesis' 46 rigid, semantic points, §4.4.4; see ``labdrone/data/face/SOURCES.md``).
- `FaceModel` is what the pose estimator uses: 3D points in H for a subset of the dlib landmarks
  (the jaw contour dropped, as §4.4.4 does) and a basis of per-person shape modes with their prior
  spread (eq. 4.1's S restricted to those points), adapted per person by eq. 4.3
  (`labdrone.perception.faces.shape_fit`).

CANDIDE is scaled to metres so that its outer eye corners are as far apart as the mean model's
(91.2 mm; the adult mean outer canthal distance is about 90 mm). The overall size of a face is not
observable from one camera (it trades with the distance), so translations are metric only up to
this assumed size.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.data import data_path

__all__ = [
    "N_LANDMARKS",
    "JAW",
    "RIGHT_BROW",
    "LEFT_BROW",
    "NOSE",
    "RIGHT_EYE",
    "LEFT_EYE",
    "MOUTH",
    "NON_CONTOUR",
    "DLIB_TO_CANDIDE",
    "MEAN68_OUTER_EYE_DISTANCE_M",
    "CandideUnit",
    "CandideModel",
    "FaceModel",
    "load_candide3",
    "load_mean68",
    "mean68_depths",
    "ModelFormatError",
]

N_LANDMARKS = 68
# dlib / iBUG-68 index groups ("right" is the subject's right: the image left of a facing camera).
JAW = tuple(range(0, 17))
RIGHT_BROW = tuple(range(17, 22))
LEFT_BROW = tuple(range(22, 27))
NOSE = tuple(range(27, 36))
RIGHT_EYE = tuple(range(36, 42))
LEFT_EYE = tuple(range(42, 48))
MOUTH = tuple(range(48, 68))
NON_CONTOUR = tuple(range(17, 68))

# dlib landmark -> CANDIDE-3 vertex (SOURCES.md; from MarekKowalski/FaceSwap). The eye-lid pairs
# mix CANDIDE's lid ring (97-100, 105-108) and eyeball vertices (103, 104, 109, 110), 1.7 mm apart.
DLIB_TO_CANDIDE: tuple[tuple[int, int], ...] = (
    (0, 62), (2, 61), (4, 63), (7, 65), (8, 10), (9, 32), (12, 30), (14, 28), (16, 29),
    (17, 48), (19, 49), (21, 50), (22, 17), (24, 16), (26, 15),
    (28, 94), (30, 5), (31, 59), (32, 112), (33, 6), (34, 111), (35, 26),
    (36, 53), (37, 98), (38, 104), (39, 56), (40, 110), (41, 100),
    (42, 23), (43, 103), (44, 97), (45, 20), (46, 99), (47, 109),
    (48, 64), (49, 80), (51, 7), (53, 79), (54, 31), (55, 85), (57, 8), (59, 86),
    (60, 89), (62, 87), (64, 88), (66, 40),
)

MEAN68_OUTER_EYE_DISTANCE_M = 0.09124536  # |p36 - p45| of face_model_68.txt (mm -> m)

# CANDIDE (x, y up, z to the viewer) -> head frame H (x, y down, z into the head).
_CANDIDE_TO_HEAD = np.array([1.0, -1.0, -1.0])


class ModelFormatError(ValueError):
    """A face model file is not in the expected format."""


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------------- CANDIDE-3
@dataclass(frozen=True, eq=False)
class CandideUnit:
    """One CANDIDE-3 animation or shape unit: a displacement field on some vertices.

    Attributes
    ----------
    name : str
        The unit's comment line in the file (e.g. ``"AUV3   Brow lowerer (AU4)"``, ``"Mouth width"``).
    vertices : ndarray (k,) int
        The vertices it moves.
    displacements : ndarray (k, 3)
        Their displacement for a unit parameter, in the file's frame and units (y up, z to the viewer).
    """

    name: str
    vertices: NDArray[np.int64]
    displacements: NDArray[np.float64]

    def dense(self, n_vertices: int) -> NDArray[np.float64]:
        """The dense (n_vertices, 3) displacement field (zeros off the unit's vertices)."""
        d = np.zeros((n_vertices, 3))
        np.add.at(d, self.vertices, self.displacements)
        return d


@dataclass(frozen=True, eq=False)
class CandideModel:
    """The parsed CANDIDE-3 model, in the file's own frame and units (thesis eq. 4.1).

    Attributes
    ----------
    vertices : ndarray (n, 3)
        Standard shape G: x to the model's left (image right), y up, z towards the viewer.
    faces : ndarray (f, 3) int
        Triangles (vertex indices).
    animation_units : tuple of CandideUnit
        The columns of A (65 in CANDIDE-3.1.6: AUV0-AUV14 and the MPEG-4 FAPs).
    shape_units : tuple of CandideUnit
        The columns of S (14 in CANDIDE-3.1.6).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    animation_units: tuple[CandideUnit, ...]
    shape_units: tuple[CandideUnit, ...]

    def animation_unit(self, prefix: str) -> CandideUnit:
        """The animation unit whose name starts with ``prefix`` (e.g. ``"AUV3"``)."""
        for u in self.animation_units:
            if u.name.split()[0] == prefix or u.name.startswith(prefix):
                return u
        raise KeyError(f"CANDIDE-3 has no animation unit {prefix!r}; names start with "
                       f"{sorted({u.name.split()[0] for u in self.animation_units})[:12]}...")

    def shape(self, tau_s: Any = None, tau_a: Any = None) -> NDArray[np.float64]:
        """Vertices ``g = G + S tau_s + A tau_a`` (eq. 4.1), (n, 3), file frame and units."""
        g = np.array(self.vertices, dtype=float)
        for units, tau, what in ((self.shape_units, tau_s, "tau_s"), (self.animation_units, tau_a, "tau_a")):
            if tau is None:
                continue
            tau = np.asarray(tau, dtype=float).reshape(-1)
            if tau.shape != (len(units),):
                raise ValueError(f"CandideModel.shape: {what} must have {len(units)} values; got {tau.shape[0]}")
            for u, v in zip(units, tau):
                if v != 0.0:
                    g[u.vertices] += v * u.displacements
        return g


class _Lines:
    """Cursor over the data lines of a .wfm file, remembering the comments before each."""

    def __init__(self, text: str, path: Path) -> None:
        self.lines = text.splitlines()
        self.i = 0
        self.path = path

    def error(self, what: str) -> ModelFormatError:
        return ModelFormatError(f"{self.path}: line {self.i + 1}: {what}")

    def skip_to(self, header: str) -> None:
        while self.i < len(self.lines):
            if self.lines[self.i].strip().startswith(f"# {header}"):
                self.i += 1
                return
            self.i += 1
        raise ModelFormatError(f"{self.path}: no '# {header}' section; expected a CANDIDE .wfm file")

    def data(self) -> tuple[list[str], list[str]]:
        """(comments since the last data line, the next data line's fields)."""
        comments: list[str] = []
        while self.i < len(self.lines):
            s = self.lines[self.i].strip()
            self.i += 1
            if not s:
                continue
            if s.startswith("#"):
                comments.append(s.lstrip("#").strip())
                continue
            return comments, s.split()
        raise ModelFormatError(f"{self.path}: unexpected end of file")

    def count(self, what: str) -> tuple[list[str], int]:
        comments, fields = self.data()
        if len(fields) != 1 or not fields[0].isdigit():
            self.i -= 1
            raise self.error(f"expected the number of {what}; got {' '.join(fields)!r}")
        return comments, int(fields[0])

    def rows(self, n: int, width: int, what: str) -> list[list[str]]:
        out = []
        for _ in range(n):
            _, fields = self.data()
            if len(fields) != width:
                self.i -= 1
                raise self.error(f"expected {width} numbers for one of the {what}; got {' '.join(fields)!r}")
            out.append(fields)
        return out


def _units(cur: _Lines, what: str, n_vertices: int) -> tuple[CandideUnit, ...]:
    _, n = cur.count(what)
    units = []
    for _ in range(n):
        comments, k = cur.count(f"vertices of a {what[:-1]}")
        rows = cur.rows(k, 4, f"{what} entries")
        idx = np.array([int(r[0]) for r in rows], dtype=np.int64)
        if np.any((idx < 0) | (idx >= n_vertices)):
            raise cur.error(f"a {what[:-1]} moves a vertex outside 0..{n_vertices - 1}")
        disp = np.array([[float(x) for x in r[1:]] for r in rows])
        name = comments[0] if comments else f"unit {len(units)}"
        units.append(CandideUnit(name, _readonly(idx), _readonly(disp)))
    return tuple(units)


@functools.lru_cache(maxsize=4)
def load_candide3(path: str | Path | None = None) -> CandideModel:
    """Parse a CANDIDE ``.wfm`` file (default: the shipped ``face/candide3.wfm``).

    Raises `ModelFormatError` naming the file, the line and what was expected.
    """
    p = Path(path) if path is not None else data_path("face/candide3.wfm")
    cur = _Lines(p.read_text(encoding="latin-1"), p)
    cur.skip_to("VERTEX LIST")
    _, n = cur.count("vertices")
    vertices = np.array(cur.rows(n, 3, "vertices"), dtype=float)
    cur.skip_to("FACE LIST")
    _, m = cur.count("faces")
    faces = np.array(cur.rows(m, 3, "faces"), dtype=np.int64)
    if np.any((faces < 0) | (faces >= n)):
        raise ModelFormatError(f"{p}: a face refers to a vertex outside 0..{n - 1}")
    cur.skip_to("ANIMATION UNITS LIST")
    animation = _units(cur, "animation units", n)
    cur.skip_to("SHAPE UNITS LIST")
    shape = _units(cur, "shape units", n)
    return CandideModel(_readonly(vertices), _readonly(faces), animation, shape)


# ---------------------------------------------------------------------------------- 68-point mean
@functools.lru_cache(maxsize=4)
def load_mean68(path: str | Path | None = None) -> NDArray[np.float64]:
    """The (68, 3) mean landmark shape in metres, in the file's frame (x right, y down, z into
    the head; origin near the face centre). Default file: the shipped ``face/face_model_68.txt``.
    """
    p = Path(path) if path is not None else data_path("face/face_model_68.txt")
    try:
        values = np.array(p.read_text().split(), dtype=float)
    except ValueError:
        raise ModelFormatError(f"{p}: expected 204 numbers (all x, then all y, then all z)") from None
    if values.shape != (3 * N_LANDMARKS,) or not np.all(np.isfinite(values)):
        raise ModelFormatError(f"{p}: expected 204 finite numbers (68 x, 68 y, 68 z); got {values.shape[0]}")
    return _readonly(values.reshape(3, N_LANDMARKS).T * 1e-3)


def _eye_origin(points68: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (points68[36] + points68[45])


@functools.lru_cache(maxsize=1)
def mean68_depths() -> NDArray[np.float64]:
    """(68,) depth z (m) of each landmark of the mean model in the head frame H (origin at the
    outer-eye-corner midpoint); used to frontalise landmarks (`labdrone.perception.faces.cues`)."""
    m = load_mean68()
    return _readonly(m[:, 2] - _eye_origin(m)[2])


def _similarity_free_basis(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orthonormal (2K - 4, K, 3) basis of in-plane (x, y) point displacements with the 2D
    similarity modes (translation x, y, scale, rotation about z) removed: these are explained by
    the pose and would otherwise trade with it. The depth component is exactly zero."""
    k = len(points)
    c = points[:, :2] - points[:, :2].mean(axis=0)
    modes = np.zeros((4, k, 2))
    modes[0, :, 0] = 1.0
    modes[1, :, 1] = 1.0
    modes[2] = c
    modes[3, :, 0], modes[3, :, 1] = -c[:, 1], c[:, 0]
    u = np.linalg.qr(modes.reshape(4, -1).T)[0]  # (2K, 4)
    f = np.eye(2 * k) - u @ u.T  # projector onto the complement
    q, s, _ = np.linalg.svd(f)
    rank = int(np.sum(s > 1e-9))
    basis = np.zeros((rank, k, 3))
    basis[:, :, :2] = q[:, :rank].T.reshape(rank, k, 2)
    return basis


# ---------------------------------------------------------------------------------- FaceModel
@dataclass(frozen=True, eq=False)
class FaceModel:
    """A rigid 3D face for PnP, with per-person shape modes (thesis eq. 4.1, 4.3).

    Attributes
    ----------
    name : str
        ``"mean68"`` or ``"candide3"`` (``"+adapted"`` after `adapted`).
    landmark_indices : ndarray (K,) int
        The dlib landmarks the model has a 3D point for (the jaw contour excluded by default).
    points : ndarray (K, 3)
        Their 3D position (m) in the head frame H.
    shape_basis : ndarray (m, K, 3)
        Per-person shape modes: displacement (m) of the points per unit parameter (eq. 4.1's S).
    shape_sigma : ndarray (m,)
        Prior standard deviation of each shape parameter (the regulariser of eq. 4.3).
    shape_params : ndarray (m,)
        The parameters ``tau_s`` already applied to ``points`` (zeros for the generic model).
    """

    name: str
    landmark_indices: NDArray[np.int64]
    points: NDArray[np.float64]
    shape_basis: NDArray[np.float64]
    shape_sigma: NDArray[np.float64]
    shape_params: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        idx = np.asarray(self.landmark_indices, dtype=np.int64).reshape(-1)
        pts = np.asarray(self.points, dtype=float)
        k = len(idx)
        if k < 6 or pts.shape != (k, 3) or not np.all(np.isfinite(pts)):
            raise ValueError(f"FaceModel {self.name}: points must be finite ({k}, 3) for {k} >= 6 landmarks; "
                             f"got shape {pts.shape}")
        if np.any((idx < 0) | (idx >= N_LANDMARKS)) or len(set(idx.tolist())) != k:
            raise ValueError(f"FaceModel {self.name}: landmark_indices must be distinct dlib indices 0..67")
        basis = np.asarray(self.shape_basis, dtype=float).reshape(-1, k, 3)
        sigma = np.asarray(self.shape_sigma, dtype=float).reshape(-1)
        if sigma.shape != (basis.shape[0],) or np.any(sigma <= 0.0):
            raise ValueError(f"FaceModel {self.name}: shape_sigma must be {basis.shape[0]} positive values")
        params = np.zeros(basis.shape[0]) if self.shape_params is None else np.asarray(self.shape_params, float)
        if params.shape != sigma.shape:
            raise ValueError(f"FaceModel {self.name}: shape_params must have {sigma.shape[0]} values")
        for key, value in (("landmark_indices", idx), ("points", pts), ("shape_basis", basis),
                           ("shape_sigma", sigma), ("shape_params", params)):
            object.__setattr__(self, key, _readonly(value))

    # ------------------------------------------------------------------ construction
    @classmethod
    def mean68(cls, *, exclude_contour: bool = True, shape_sigma_m: float = 0.003) -> "FaceModel":
        """The mean 68-landmark shape; 51 points without the jaw contour (dlib 17-67).

        Shape modes: every in-plane (x, y) displacement of the points except the 2D similarity
        ones (which the pose explains), orthonormal, prior spread ``shape_sigma_m`` (m) per mode;
        depth is not adapted (a frontal neutral view does not observe it).
        """
        m = load_mean68()
        idx = np.array(NON_CONTOUR if exclude_contour else range(N_LANDMARKS), dtype=np.int64)
        pts = m[idx] - _eye_origin(m)
        basis = _similarity_free_basis(pts)
        return cls("mean68", idx, pts, basis, np.full(len(basis), float(shape_sigma_m)))

    @classmethod
    def candide3(cls, *, exclude_contour: bool = True, shape_sigma: float = 0.5,
                 outer_eye_distance_m: float = MEAN68_OUTER_EYE_DISTANCE_M) -> "FaceModel":
        """CANDIDE-3 at the `DLIB_TO_CANDIDE` vertices; 37 points without the 9 jaw-contour pairs.

        Shape modes: CANDIDE's shape units that move at least one of these points, prior spread
        ``shape_sigma`` (unit parameters; a unit moves vertices by about 0.1 model unit = 11 mm).
        """
        c = load_candide3()
        pairs = [(d, v) for d, v in DLIB_TO_CANDIDE if not (exclude_contour and d in JAW)]
        idx = np.array([d for d, _ in pairs], dtype=np.int64)
        vtx = np.array([v for _, v in pairs], dtype=np.int64)
        scale = outer_eye_distance_m / float(np.linalg.norm(c.vertices[20] - c.vertices[53]))
        head = c.vertices * _CANDIDE_TO_HEAD * scale
        origin = 0.5 * (head[20] + head[53])
        pts = head[vtx] - origin
        basis = []
        for unit in c.shape_units:
            d = unit.dense(len(c.vertices))[vtx] * _CANDIDE_TO_HEAD * scale
            if np.abs(d).max() > 0.0:
                basis.append(d)
        return cls("candide3", idx, pts, np.array(basis), np.full(len(basis), float(shape_sigma)))

    # ------------------------------------------------------------------ use
    @property
    def n_points(self) -> int:
        return int(len(self.landmark_indices))

    @property
    def is_adapted(self) -> bool:
        return bool(np.any(self.shape_params != 0.0))

    def adapted(self, tau_s: Any) -> "FaceModel":
        """This model with shape parameters ``tau_s`` (m,) applied: ``P = G + S tau_s`` (eq. 4.1)."""
        tau = np.asarray(tau_s, dtype=float).reshape(-1)
        if tau.shape != self.shape_sigma.shape or not np.all(np.isfinite(tau)):
            raise ValueError(f"FaceModel.adapted({self.name}): tau_s must be {self.shape_sigma.shape[0]} finite values; "
                             f"got shape {tau.shape}")
        base = self.points - np.tensordot(self.shape_params, self.shape_basis, axes=1)
        name = self.name if self.name.endswith("+adapted") else f"{self.name}+adapted"
        return replace(self, name=name, points=base + np.tensordot(tau, self.shape_basis, axes=1), shape_params=tau)

    def generic(self) -> "FaceModel":
        """This model with its shape parameters back to zero."""
        base = self.points - np.tensordot(self.shape_params, self.shape_basis, axes=1)
        return replace(self, name=self.name.removesuffix("+adapted"), points=base,
                       shape_params=np.zeros_like(self.shape_params))

    def select(self, landmarks: Any) -> NDArray[np.float64]:
        """The (K, 2) rows of a (68, 2) landmark array that correspond to `points`."""
        a = np.asarray(landmarks, dtype=float)
        if a.shape != (N_LANDMARKS, 2):
            raise ValueError(f"FaceModel.select: landmarks must be (68, 2) px; got shape {a.shape}")
        return a[self.landmark_indices]

    @property
    def outer_eye_distance_m(self) -> float:
        """Distance (m) between the outer eye corners (dlib 36, 45) if both are in the model."""
        where = {int(d): i for i, d in enumerate(self.landmark_indices)}
        if 36 not in where or 45 not in where:
            return math.nan
        return float(np.linalg.norm(self.points[where[36]] - self.points[where[45]]))
