"""A real face photograph as a deformable 3D mesh: the synthetic student's face.

The photograph is scikit-image's ``astronaut()`` (NASA portrait of Eileen Collins, public domain,
shipped inside scikit-image: no download). Its 68 dlib landmarks were found once with dlib's HOG
frontal-face detector (no upsampling) and the 68-point predictor of `face-recognition-models`, and
are shipped below as integers (`ASTRONAUT_LANDMARKS_PX`); ``tests/sim/test_student.py`` re-runs
dlib on the photograph and checks them, so a changed photograph or predictor cannot go unnoticed.

3D: the mean 68-point shape (``labdrone/data/face/face_model_68.txt``) is fitted to the photo's
landmarks by a 2D similarity (scale, in-plane rotation, translation; least squares, Umeyama); each
landmark keeps the photo's x, y (mapped into the model's frame) and takes the model's depth z. The
head frame H has the axes of ``face_model_68.txt`` (x to the subject's left, y down, z into the
head: OpenCV camera axes when the face looks straight into the camera), metres, and its origin at
the midpoint of the outer eye corners (dlib 36, 45), as in ``labdrone.perception.faces.model``.

Expressions (displacements in H, added before the head is posed and projected):

- smile: the photograph smiles (AU12 with the lips apart). The *neutral* face (``smile = 0``) is
  derived from it: mouth corners moved in until the mouth width over the outer inter-ocular
  distance equals the mean shape's (0.63; the photo's is 0.75) and down by 0.04 IOD, the lips
  closed (the inner lips meet; the outer lips and the chin follow part of the way). ``smile = 1``
  is the photograph's own smile: from neutral the corners go out ~0.06 IOD each and up 0.04 IOD.
- AU4 (brow lowerer): the brows (17-26) move down by 10 % of the outer inter-ocular distance
  (36-45) at the inner ends, 5 % at the outer ends (mean 8 %), and the inner ends 3 % towards
  the midline (corrugator pull), scaled by the intensity; a forehead row above them follows half
  way. 8 % is the low end of the usual 8-12 %: this face's brows sit close to its eyes, and with
  more they nearly touch the upper lids and dlib loses them in some near-frontal poses.

`MeshWarper` renders a posed face: a triangle mesh (Delaunay, the mouth along its lip contours)
over the landmarks, a forehead row above the brows, a head ring (an ellipse of points round the
face covering hair and neck, rigid with the head) and points on the output frame's border (fixed:
the background stays put and the band between head ring and border stretches).
Each output pixel takes its source through the affine map of the triangle it falls in (inverse
maps gathered per pixel, one ``cv2.remap``); triangles are rasterised far to near, so when the
head turns the nearer surface (nose, near cheek) covers the farther one.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.data import data_path

__all__ = [
    "ASTRONAUT_LANDMARKS_PX",
    "FaceModel",
    "MeshWarper",
    "astronaut_face",
    "astronaut_photo",
    "build_face",
    "load_mean_shape",
    "fit_similarity",
]

# dlib 19.24/20.0, shape_predictor_68_face_landmarks.dat, HOG detector without upsampling
# (box (179, 83)-(266, 170)) on skimage.data.astronaut() as grey; pixel-centre coordinates.
ASTRONAUT_LANDMARKS_PX: tuple[tuple[int, int], ...] = (
    (179, 104), (179, 116), (180, 128), (181, 139), (185, 151), (191, 160), (200, 169), (209, 176),
    (221, 178), (232, 177), (243, 171), (253, 164), (260, 154), (265, 144), (268, 132), (270, 121),
    (272, 109), (186, 94), (192, 88), (200, 87), (208, 89), (216, 92), (236, 94), (244, 91),
    (252, 91), (260, 92), (265, 98), (226, 102), (225, 111), (225, 119), (225, 127), (214, 131),
    (219, 133), (224, 134), (229, 133), (234, 132), (195, 101), (200, 98), (207, 98), (212, 104),
    (206, 104), (200, 104), (237, 105), (243, 100), (250, 100), (255, 104), (250, 106), (244, 106),
    (200, 139), (209, 139), (218, 139), (223, 141), (230, 140), (237, 140), (245, 141), (237, 151),
    (229, 155), (222, 155), (216, 154), (208, 149), (203, 140), (218, 143), (223, 144), (229, 143),
    (243, 142), (229, 150), (223, 150), (217, 149),
)

BROWS = np.arange(17, 27)
MOUTH = np.arange(48, 68)
MEAN_SHAPE_MOUTH_RATIO = 0.63  # |48-54| / |36-45| of face_model_68.txt (57.7 mm / 91.2 mm)

# AU4 at intensity 1, fractions of the outer inter-ocular distance, brow points 17..26
_AU4_DROP = np.array([0.05, 0.07, 0.085, 0.095, 0.10, 0.10, 0.095, 0.085, 0.07, 0.05])
_AU4_MEDIAL = np.array([0.0, 0.0, 0.01, 0.02, 0.03, 0.03, 0.02, 0.01, 0.0, 0.0])
_CORNER_DROP = 0.04  # neutral mouth corners below the photo's smiling ones, fraction of IOD
_FOREHEAD_ROW = 0.15  # forehead mesh row above the brows, fraction of IOD

Points2 = NDArray[np.float64]  # (N, 2)
Points3 = NDArray[np.float64]  # (N, 3)


def load_mean_shape() -> Points3:
    """The shipped mean 68-landmark shape, (68, 3) m, y down, z into the head (face_model_68.txt)."""
    path = data_path("face/face_model_68.txt")
    values = np.loadtxt(path)
    if values.size != 204:
        raise ValueError(f"{path}: expected 204 numbers (x, y, z of 68 landmarks); got {values.size}")
    return values.reshape(3, 68).T * 1e-3


def fit_similarity(src: Points2, dst: Points2) -> NDArray[np.float64]:
    """Least-squares similarity ``dst ≈ s R src + t`` (Umeyama 1991, eq. 40-42), as a (2, 3) matrix.

    Parameters
    ----------
    src, dst : (N, 2) corresponding points, any consistent units; N >= 2.
    """
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sig) @ d) / (a**2).sum(1).mean())
    return np.hstack([scale * rot, (mu_d - scale * rot @ mu_s)[:, None]])


def _apply(affine: NDArray[np.float64], pts: Points2) -> Points2:
    return pts @ affine[:, :2].T + affine[:, 2]


@dataclass(frozen=True, eq=False)
class FaceModel:
    """A face photograph with its landmarks lifted to 3D in the head frame H (see module docstring).

    Attributes
    ----------
    photo : (h, w, 3) uint8 BGR, the photograph.
    landmarks_px : (68, 2) float, the photo's dlib landmarks, px.
    photo_head : (68, 3) m in H, the landmarks as photographed (au4 = 0, smile = 1).
    neutral_offset : (68, 3) m in H, photo -> neutral face (smile = 0).
    au4_offset : (68, 3) m in H, the brow lowering at AU4 intensity 1.
    support_px : (S, 2) px, the mesh's other head vertices in the photo: a forehead row just above
        the brows (it follows half of their AU4 motion, so the brow's texture moves with the brow
        instead of being stretched up the forehead) and the head ring.
    support_head : (S, 3) m, those vertices in H; ``support_au4_offset`` (S, 3) m their AU4 motion.
    photo_to_head : (2, 3), the similarity photo px -> H (x, y) m.
    """

    photo: NDArray[np.uint8]
    landmarks_px: Points2
    photo_head: Points3
    neutral_offset: Points3
    au4_offset: Points3
    support_px: Points2
    support_head: Points3
    support_au4_offset: Points3
    photo_to_head: NDArray[np.float64]

    def landmarks_head(self, au4: float, smile: float) -> Points3:
        """The 68 landmarks in H (m), (68, 3), with AU4 and smile intensities in [0, 1] applied."""
        return self.photo_head + (1.0 - smile) * self.neutral_offset + au4 * self.au4_offset

    def vertices_head(self, au4: float, smile: float) -> Points3:
        """All head vertices of the mesh in H (m), (68 + S, 3): the landmarks, then the support."""
        return np.vstack([self.landmarks_head(au4, smile), self.support_head + au4 * self.support_au4_offset])

    @property
    def vertices_px(self) -> Points2:
        """The head vertices in the photo (px), (68 + S, 2), in the order of `vertices_head`."""
        return np.vstack([self.landmarks_px, self.support_px])


def astronaut_face(*, ring_points: int = 20) -> FaceModel:
    """The `FaceModel` of ``skimage.data.astronaut()`` with its shipped landmarks."""
    return build_face(astronaut_photo(), np.array(ASTRONAUT_LANDMARKS_PX, float), ring_points=ring_points)


def astronaut_photo() -> NDArray[np.uint8]:
    """``skimage.data.astronaut()`` as (512, 512, 3) uint8 BGR, read from scikit-image's data folder
    with OpenCV (the same pixels; skimage.data's own loader takes ~1 s to import)."""
    spec = importlib.util.find_spec("skimage")
    if spec is not None and spec.submodule_search_locations:
        photo = cv2.imread(str(Path(spec.submodule_search_locations[0]) / "data" / "astronaut.png"))
        if photo is not None:
            return photo
    from skimage import data

    return cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)


def build_face(photo: NDArray[np.uint8], landmarks_px: Points2, *, ring_points: int = 20) -> FaceModel:
    """Lift a photo's 68 landmarks to 3D and derive the neutral face, AU4 and the head ring.

    Parameters
    ----------
    photo : (h, w, 3) uint8 BGR.
    landmarks_px : (68, 2) px, dlib order, pixel-centre coordinates.
    ring_points : number of points on the head ring.
    """
    mean = load_mean_shape()
    photo_to_head = fit_similarity(landmarks_px, mean[:, :2])
    head = np.column_stack([_apply(photo_to_head, landmarks_px), mean[:, 2]])
    origin = 0.5 * (head[36] + head[45])  # H's origin: between the outer eye corners
    head -= origin
    photo_to_head[:, 2] -= origin[:2]
    iod = float(np.linalg.norm(head[36, :2] - head[45, :2]))

    neutral = np.zeros_like(head)
    # mouth corners in (to the mean shape's width) and down; the rest of the mouth follows by its
    # lateral position, so the midline does not move sideways
    centre_x = 0.5 * (head[48, 0] + head[54, 0])
    half_width = 0.5 * (head[54, 0] - head[48, 0])
    shrink = half_width - 0.5 * MEAN_SHAPE_MOUTH_RATIO * iod
    rel = (head[MOUTH, 0] - centre_x) / half_width  # -1 at 48, +1 at 54
    neutral[MOUTH, 0] = -shrink * rel
    neutral[MOUTH, 1] = _CORNER_DROP * iod * rel**2
    # close the lips: each inner-lip pair meets half-way; the outer lips and the chin follow part
    # of the way (a fuller jaw closure hides more teeth but makes dlib misplace the brows by
    # 0.03 IOD on the AU4 frames: its shape model couples them)
    for upper, lower in ((61, 67), (62, 66), (63, 65)):
        g = max(head[lower, 1] - head[upper, 1], 0.0)
        neutral[upper, 1] += 0.5 * g
        neutral[lower, 1] -= 0.5 * g
    gap = max(head[66, 1] - head[62, 1], 0.0)
    neutral[49:54, 1] += 0.25 * gap
    neutral[55:60, 1] -= 0.4 * gap
    neutral[6:11, 1] -= np.array([0.2, 0.3, 0.35, 0.3, 0.2]) * gap

    au4 = np.zeros_like(head)
    au4[BROWS, 1] = _AU4_DROP * iod
    au4[BROWS, 0] = np.sign(head[27, 0] - head[BROWS, 0]) * _AU4_MEDIAL * iod

    # forehead row: 0.15 IOD above brows 17, 19, 21, 22, 24, 26, half the brows' AU4 motion
    row = np.array([17, 19, 21, 22, 24, 26])
    iod_px = float(np.linalg.norm(landmarks_px[36] - landmarks_px[45]))
    forehead_px = landmarks_px[row] - np.array([0.0, _FOREHEAD_ROW * iod_px])
    forehead = np.column_stack([_apply(photo_to_head, forehead_px), head[row, 2] + 0.005])
    ring_px = _head_ring(landmarks_px, ring_points)
    # ring depth: that of the nearest outline landmark (jaw, brows) plus 1 cm, so the ring is
    # rigid with the head and sits just behind the face outline
    outline = np.arange(0, 27)
    nearest = np.argmin(np.linalg.norm(ring_px[:, None, :] - landmarks_px[None, outline, :], axis=2), axis=1)
    ring = np.column_stack([_apply(photo_to_head, ring_px), head[outline[nearest], 2] + 0.01])
    support_au4 = np.vstack([0.5 * au4[row], np.zeros_like(ring)])
    return FaceModel(photo=photo, landmarks_px=landmarks_px, photo_head=head, neutral_offset=neutral,
                     au4_offset=au4, support_px=np.vstack([forehead_px, ring_px]),
                     support_head=np.vstack([forehead, ring]), support_au4_offset=support_au4,
                     photo_to_head=photo_to_head)


def _head_ring(landmarks_px: Points2, n: int) -> Points2:
    """An ellipse round the face covering forehead, hair and neck (photo px), (n, 2)."""
    lo, hi = landmarks_px.min(0), landmarks_px.max(0)
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]) - 0.08 * (hi[1] - lo[1])])
    axes = np.array([1.6 * 0.5 * (hi[0] - lo[0]), 1.85 * 0.5 * (hi[1] - lo[1])])
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return centre + axes * np.column_stack([np.cos(a), np.sin(a)])


def _delaunay(points: Points2) -> NDArray[np.int32]:
    """Delaunay triangles of ``points`` (N, 2) as (T, 3) vertex indices (cv2.Subdiv2D)."""
    lo, hi = points.min(0) - 10.0, points.max(0) + 10.0
    subdiv = cv2.Subdiv2D((int(np.floor(lo[0])), int(np.floor(lo[1])),
                           int(np.ceil(hi[0] - lo[0])) + 1, int(np.ceil(hi[1] - lo[1])) + 1))
    for p in points:
        subdiv.insert((float(p[0]), float(p[1])))
    tris = []
    for t in subdiv.getTriangleList().reshape(-1, 3, 2):
        d = np.linalg.norm(points[None, :, :] - t[:, None, :], axis=2)
        idx = d.argmin(1)
        if d[np.arange(3), idx].max() < 1e-3 and len(set(idx.tolist())) == 3:
            tris.append(idx)
    return np.array(tris, dtype=np.int32)


# the mouth (dlib 48-67) triangulated along its lip contours: upper lip, lower lip, opening. The
# photo's Delaunay triangles join dlib's upper inner lip (which sits on the teeth) to the lower
# outer lip across the open mouth; closing the lips would turn them over and smear the teeth.
MOUTH_TRIANGLES = np.array([
    (48, 49, 60), (49, 61, 60), (49, 50, 61), (50, 51, 61), (51, 62, 61), (51, 63, 62), (51, 52, 63),
    (52, 53, 63), (53, 64, 63), (53, 54, 64),
    (54, 55, 64), (55, 65, 64), (55, 56, 65), (56, 66, 65), (56, 57, 66), (57, 58, 66), (58, 67, 66),
    (58, 59, 67), (59, 60, 67), (59, 48, 60),
    (60, 61, 67), (61, 66, 67), (61, 62, 66), (62, 65, 66), (62, 63, 65), (63, 64, 65),
], np.int32)
_OUTER_LIP = np.arange(48, 60)


def _crosses(p: Points2, a: int, b: int, u: int, v: int) -> bool:
    """Whether segments a-b and u-v cross at an interior point of both."""
    def side(i: int, j: int, k: int) -> float:
        return float((p[j, 0] - p[i, 0]) * (p[k, 1] - p[i, 1]) - (p[j, 1] - p[i, 1]) * (p[k, 0] - p[i, 0]))

    return side(a, b, u) * side(a, b, v) < 0 and side(u, v, a) * side(u, v, b) < 0


def _insert_edge(tris: NDArray[np.int32], points: Points2, a: int, b: int) -> NDArray[np.int32]:
    """Flip the edges that cross segment a-b until a-b is an edge (constrained Delaunay by flips,
    Sloan 1993); unchanged if a flip would make a non-convex quad."""
    tris = tris.copy()
    for _ in range(4 * len(tris)):
        if ((tris == a).any(1) & (tris == b).any(1)).any():
            return tris
        flipped = False
        for i, t in enumerate(tris):
            for j in range(3):
                u, v, p = int(t[j]), int(t[(j + 1) % 3]), int(t[(j + 2) % 3])
                if a in (u, v) or b in (u, v) or not _crosses(points, a, b, u, v):
                    continue
                other = np.flatnonzero((tris == u).any(1) & (tris == v).any(1))
                other = other[other != i]
                if len(other) != 1:
                    continue
                w = int(next(x for x in tris[other[0]] if x not in (u, v)))
                if not _crosses(points, p, w, u, v):  # non-convex quad: another crossing edge first
                    continue
                tris[i], tris[other[0]] = (p, u, w), (p, w, v)
                flipped = True
                break
            if flipped:
                break
        if not flipped:
            return tris
    return tris


def _with_mouth(tris: NDArray[np.int32], points: Points2) -> NDArray[np.int32]:
    """Make the outer lip contour (48-59) edges of the mesh and triangulate the mouth inside it by
    `MOUTH_TRIANGLES`; unchanged if the contour cannot be made of edges."""
    for a, b in zip(_OUTER_LIP, np.roll(_OUTER_LIP, -1)):
        tris = _insert_edge(tris, points, int(a), int(b))
    polygon = points[_OUTER_LIP].astype(np.float32).reshape(-1, 1, 2)
    inside = np.array([cv2.pointPolygonTest(polygon, tuple(map(float, points[t].mean(0))), False) > 0
                       for t in tris])
    if not (tris[inside] >= 48).all() or inside.sum() != len(MOUTH_TRIANGLES):
        return tris
    return np.vstack([tris[~inside], MOUTH_TRIANGLES])


class MeshWarper:
    """Piecewise-affine warp of a source image by a fixed triangle mesh with moving vertices.

    Parameters
    ----------
    src_points : (N, 2) px in the source image (photo), the mesh vertices.
    size : (width, height) of the output, px.
    head_vertices : (N,) bool, the vertices rigid with the head (for the head mask).

    The triangulation is computed once: Delaunay on ``src_points``, the mouth along its lip
    contours when the first 68 vertices are dlib's landmarks (`MOUTH_TRIANGLES`); at most 254
    triangles (uint8 ids).
    """

    def __init__(self, src_points: Points2, *, size: tuple[int, int],
                 head_vertices: NDArray[np.bool_]) -> None:
        self.src_points = np.asarray(src_points, float)
        self.size = size
        self.triangles = _with_mouth(_delaunay(self.src_points), self.src_points)
        if len(self.triangles) > 254:
            raise ValueError(f"MeshWarper: {len(self.triangles)} triangles; at most 254 supported")
        self.head_triangle = head_vertices[self.triangles].all(1)
        w, h = size
        self._y, self._x = np.mgrid[0:h, 0:w].astype(np.float32)
        self._map_x = np.empty((h, w), np.float32)  # work buffers, rewritten by every `warp`
        self._map_y = np.empty((h, w), np.float32)
        self._tmp = np.empty((h, w), np.float32)

    def warp(self, image: NDArray[np.uint8], dst_points: Points2, depth: NDArray[np.float64]
             ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """The source ``image`` warped so that ``src_points`` land on ``dst_points``.

        Parameters
        ----------
        image : (h, w, 3) uint8, the source.
        dst_points : (N, 2) px in the output.
        depth : (N,) m, the vertices' depth along the optical axis (rasterisation order, far first).

        Returns
        -------
        The (H, W, 3) uint8 output and the (H, W) uint8 id of the triangle each pixel shows (for
        `head_mask`).
        """
        tri = self.triangles
        d = dst_points[tri]  # (T, 3, 2)
        # inverse affine per triangle, [x y 1] @ m = [sx sy] at its three vertices
        dh = np.concatenate([d, np.ones((len(tri), 3, 1))], axis=2)
        ok = np.abs(np.linalg.det(dh)) > 1e-9
        coeffs = np.zeros((6, 256), np.float32)  # row j: coefficient j of every triangle id
        m = np.linalg.solve(dh[ok], self.src_points[tri[ok]])  # (T', 3, 2)
        coeffs[0:3, np.flatnonzero(ok)] = m[:, :, 0].T
        coeffs[3:6, np.flatnonzero(ok)] = m[:, :, 1].T
        ids = np.full((self.size[1], self.size[0]), 255, np.uint8)
        fixed = np.round(d * 16.0).astype(np.int32)  # 4 fractional bits for fillConvexPoly
        for k in np.argsort(-depth[tri].mean(1)):  # painter's order: far first, near on top
            if ok[k]:
                cv2.fillConvexPoly(ids, fixed[k], int(k), cv2.LINE_8, 4)
        holes = ids == 255
        if holes.any():  # pixels no triangle covers (around folds) take a neighbour's map
            grown = cv2.dilate(np.where(holes, 0, ids).astype(np.uint8), np.ones((3, 3), np.uint8),
                               iterations=2)
            ids[holes] = grown[holes]
        # per-pixel affine coefficients by table look-up (cv2.LUT: ~3x faster than np.take)
        map_x, map_y, tmp = self._map_x, self._map_y, self._tmp
        for dst, first in ((map_x, 0), (map_y, 3)):
            cv2.LUT(ids, coeffs[first].reshape(1, 256), dst=dst)
            dst *= self._x
            cv2.LUT(ids, coeffs[first + 1].reshape(1, 256), dst=tmp)
            tmp *= self._y
            dst += tmp
            dst += cv2.LUT(ids, coeffs[first + 2].reshape(1, 256), dst=tmp)
        out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out, ids

    def head_mask(self, ids: NDArray[np.uint8]) -> NDArray[np.bool_]:
        """(H, W) bool: the pixels of ``ids`` (from `warp`) that show a head triangle."""
        table = np.zeros(256, bool)
        table[: len(self.triangles)] = self.head_triangle
        return table[ids]
