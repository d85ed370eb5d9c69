"""Render the lab's textured planes into a pinhole camera with ``cv2.warpPerspective``.

For a plane whose texture pixel (u, v) lies at ``p_world = M [u, v, 1]^T`` (`world.Plane`), and a
camera with intrinsics K and ``world_to_camera = [R | t]``, the image of the plane is the
plane-induced homography (Hartley & Zisserman, Multiple View Geometry, ch. 13, "Scene planes")

    H = K [R | t] M          (texture pixels -> image pixels, 3x3)

`Renderer.plane_homography` returns exactly this H: the truth the perception tests compare with.
Rendering warps each visible plane's texture through H into the bounding box of its clipped image
polygon (painter's order: room shell first, then objects far to near by centre distance, which
suits objects standing apart, as in a lab; interpenetrating or nested objects can be misordered),
masked by the polygon. Planes seen from behind, behind the camera or off the image are culled.
Polygons are clipped against a near plane in front of the camera first, so planes partly behind
the camera are drawn correctly. Minified textures are sampled from an image pyramid (the level
from the homography's local scale) to avoid aliasing. Images are grayscale, pinhole unless the
camera asks for its plumb-bob distortion (then ``render`` applies it with a fixed remap).
The teacher's head, a textured 3D face mesh on the portrait (`labdrone.drone.sim.teacher_head`),
is painted after the planes, before the distortion.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import invert_transform
from labdrone.lab import CameraConfig, LabConfig

from .teacher_head import teacher_head
from .world import Plane, Scene

__all__ = ["Renderer"]

_NEAR_M = 0.03  # near clipping plane (m in front of the optical centre)
_MAX_LEVELS = 5
_LIVE_CACHE = 16  # live-texture entries kept (frames in flight between capture and development)


def _clip_near(points_cam: NDArray[np.float64], near: float) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a convex polygon (N, 3) to z >= near; may return < 3 points."""
    out = []
    pts = points_cam.tolist()
    prev = pts[-1]
    for cur in pts:
        prev_in, cur_in = prev[2] >= near, cur[2] >= near
        if prev_in != cur_in:
            s = (near - prev[2]) / (cur[2] - prev[2])
            out.append([prev[0] + s * (cur[0] - prev[0]), prev[1] + s * (cur[1] - prev[1]), near])
        if cur_in:
            out.append(cur)
        prev = cur
    return np.array(out) if out else np.zeros((0, 3))


def _clip_rect(poly: NDArray[np.float64], x0: float, y0: float, x1: float, y1: float) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a convex 2D polygon (N, 2) to the rectangle [x0, x1] x [y0, y1]."""
    pts = [(float(a), float(b)) for a, b in poly]
    for axis, bound, keep_above in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        if not pts:
            break
        out = []
        prev = pts[-1]
        prev_in = prev[axis] >= bound if keep_above else prev[axis] <= bound
        for cur in pts:
            cur_in = cur[axis] >= bound if keep_above else cur[axis] <= bound
            if cur_in != prev_in:
                s = (bound - prev[axis]) / (cur[axis] - prev[axis])
                out.append((prev[0] + s * (cur[0] - prev[0]), prev[1] + s * (cur[1] - prev[1])))
            if cur_in:
                out.append(cur)
            prev, prev_in = cur, cur_in
        pts = out
    return np.array(pts) if pts else np.zeros((0, 2))


class Renderer:
    """Renders either camera of a lab at any pose.

    Parameters
    ----------
    lab : LabConfig
        The lab description (cameras, room, objects).
    scene : Scene, optional
        A prebuilt scene (the simulator shares one between renderer and dynamics).
    """

    def __init__(self, lab: LabConfig, *, scene: Scene | None = None) -> None:
        self.lab = lab
        self.scene = scene if scene is not None else Scene(lab)
        self._planes = self.scene.planes
        self._pyramids: dict[str, list[NDArray[np.uint8]]] = {}
        for p in self._planes:
            if p.screen_px is None:
                self._pyramids[p.name] = self._pyramid(p.texture)
        self._distort_maps: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]] = {}
        # geometry of every plane, cached; moving planes are refreshed per time asked
        n = len(self._planes)
        self._corners = np.zeros((n, 4, 3))
        self._centres = np.zeros((n, 3))
        self._normals = np.zeros((n, 3))
        self._pix2world = np.zeros((n, 4, 3))
        self._moving = [i for i, p in enumerate(self._planes) if p.moving]
        self._geometry_t: float | None = None
        for i in range(n):
            self._set_geometry(i, 0.0)
        self._room_first = sorted(range(n), key=lambda i: not self._planes[i].room)
        # live textures by (plane, t): a frame's SLAM thumbnail and its later development share them
        self._live: dict[tuple[str, float], list[NDArray[np.uint8]]] = {}
        # the teacher's textured 3D head over the portrait (drone.sim.teacher_head), drawn last
        self.teacher_head = teacher_head(lab) if "teacher" in {p.name for p in self._planes} else None

    def _set_geometry(self, i: int, t: float) -> None:
        plane = self._planes[i]
        pose = plane.pose(t)
        self._corners[i] = plane.corners_world(t)
        self._centres[i] = pose[:3, 3]
        self._normals[i] = -pose[:3, 2]  # the visible side
        self._pix2world[i] = plane.pixel_to_world(t)

    def _geometry_at(self, t: float) -> None:
        if self._moving and t != self._geometry_t:
            for i in self._moving:
                self._set_geometry(i, t)
            self._geometry_t = t

    @staticmethod
    def _pyramid(texture: NDArray[np.uint8]) -> list[NDArray[np.uint8]]:
        levels = [texture]
        while len(levels) < _MAX_LEVELS and min(levels[-1].shape[:2]) >= 16:
            levels.append(cv2.pyrDown(levels[-1]))
        return levels

    # ----------------------------------------------------------------------------------------

    def camera(self, camera_name: str) -> CameraConfig:
        """The camera config called "front" or "bottom"."""
        return self.lab.camera(camera_name)

    def plane_homography(self, plane_name: str, camera_name: str, camera_to_world: NDArray[np.float64], *,
                         t: float = 0.0) -> NDArray[np.float64]:
        """The true homography (3, 3) from the plane's texture pixels (u, v of its PNG, pixel
        centres at integers) to pinhole image pixels of ``camera_name`` at ``camera_to_world``
        (4, 4, camera axes in OpenCV convention), at time ``t`` (s) for moving planes.
        Normalised so that H[2, 2] = 1 when possible."""
        cam = self.camera(camera_name)
        h = self._homography(self.scene.plane(plane_name), cam.K, invert_transform(camera_to_world), t)
        if abs(h[2, 2]) > 1e-12:
            h = h / h[2, 2]
        return h

    def texture(self, plane_name: str, *, t: float = 0.0) -> NDArray[np.uint8]:
        """The texture (H, W) uint8 of a plane at time ``t`` (the source image of its homography)."""
        return self.scene.plane(plane_name).texture_at(t)

    def render(self, camera_name: str, camera_to_world: NDArray[np.float64], *, t: float = 0.0,
               distort: bool | None = None, scale: float = 1.0) -> NDArray[np.uint8]:
        """Image (H, W) uint8 seen by ``camera_name`` at pose ``camera_to_world`` (4, 4) at time
        ``t`` (s). ``distort`` (default: the camera's ``render_distortion``) applies its plumb-bob
        distortion after the pinhole rendering. ``scale`` < 1 renders a pinhole thumbnail of
        round(scale * W) x round(scale * H) pixels (no distortion), e.g. for sensor models."""
        cam = self.camera(camera_name)
        world_to_camera = invert_transform(np.asarray(camera_to_world, dtype=float))
        k = cam.K
        width, height = cam.width, cam.height
        if scale != 1.0:
            # pixel centres: u' = s (u + 0.5) - 0.5
            k = np.diag([scale, scale, 1.0]) @ k + np.array([[0, 0, 0.5 * scale - 0.5], [0, 0, 0.5 * scale - 0.5], [0, 0, 0]])
            width, height = max(1, round(scale * width)), max(1, round(scale * height))
            distort = False
        image = np.zeros((height, width), np.uint8)
        self._geometry_at(t)
        cam_pos = np.asarray(camera_to_world, dtype=float)[:3, 3]
        # vectorised culling: back faces, planes wholly behind the near plane or off one image side
        facing = np.einsum("ij,ij->i", cam_pos - self._centres, self._normals) > 1e-6
        pc = self._corners @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]  # (N, 4, 3)
        z = pc[..., 2]
        in_front = z >= _NEAR_M
        zs = np.where(in_front, z, 1.0)
        u = k[0, 0] * pc[..., 0] / zs + k[0, 2]
        v = k[1, 1] * pc[..., 1] / zs + k[1, 2]
        all_front = in_front.all(axis=1)
        off = all_front & ((u < 0).all(1) | (u > width).all(1) | (v < 0).all(1) | (v > height).all(1))
        keep = facing & in_front.any(axis=1) & ~off
        room = [i for i in self._room_first if keep[i] and self._planes[i].room]
        objects = [i for i in range(len(self._planes)) if keep[i] and not self._planes[i].room]
        dist = np.linalg.norm(self._centres - cam_pos, axis=1)
        objects.sort(key=lambda i: -dist[i])
        projection = k @ world_to_camera[:3, :]  # K [R | t], (3, 4)
        for i in room + objects:
            if all_front[i]:
                poly = np.column_stack((u[i], v[i]))
            else:
                clipped = _clip_near(pc[i], _NEAR_M)
                if len(clipped) < 3:
                    continue
                uvw = clipped @ k.T
                poly = uvw[:, :2] / uvw[:, 2:3]
            self._draw(image, i, poly, projection, t)
        if self.teacher_head is not None:
            self.teacher_head.draw(image, k, world_to_camera, t)
        if distort if distort is not None else cam.render_distortion:
            mx, my = self._distortion_maps(cam)
            image = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return image

    def visible_fraction(self, plane_name: str, camera_name: str, camera_to_world: NDArray[np.float64], *,
                         t: float = 0.0) -> float:
        """Share of the image (0..1) covered by the plane's clipped polygon (occlusion ignored)."""
        cam = self.camera(camera_name)
        poly = self._image_polygon(self.scene.plane(plane_name), cam.K, invert_transform(camera_to_world), t)
        if poly is None:
            return 0.0
        poly = _clip_rect(poly, -2.0, -2.0, cam.width + 1.0, cam.height + 1.0)
        if len(poly) < 3:
            return 0.0
        mask = np.zeros((cam.height, cam.width), np.uint8)
        cv2.fillConvexPoly(mask, np.round(poly * 16).astype(np.int32), 1, cv2.LINE_8, 4)
        return float(mask.mean())

    # ----------------------------------------------------------------------------------------

    @staticmethod
    def _homography(plane: Plane, k: NDArray[np.float64], world_to_camera: NDArray[np.float64],
                    t: float) -> NDArray[np.float64]:
        # H = K [R | t] M  (texture pixel -> image pixel)
        return k @ world_to_camera[:3, :] @ plane.pixel_to_world(t)

    @staticmethod
    def _image_polygon(plane: Plane, k: NDArray[np.float64], world_to_camera: NDArray[np.float64],
                       t: float) -> NDArray[np.float64] | None:
        corners = plane.corners_world(t)
        cam = corners @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
        clipped = _clip_near(cam, _NEAR_M)
        if len(clipped) < 3:
            return None
        uvw = clipped @ k.T
        return uvw[:, :2] / uvw[:, 2:3]

    def _draw(self, image: NDArray[np.uint8], i: int, poly: NDArray[np.float64], projection: NDArray[np.float64],
              t: float) -> None:
        """Warp plane ``i`` into ``image`` inside its (near-clipped) image polygon ``poly``."""
        h_img, w_img = image.shape
        plane = self._planes[i]
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        if lo[0] < -2.0 or lo[1] < -2.0 or hi[0] > w_img + 1.0 or hi[1] > h_img + 1.0:
            # huge when a corner is near the camera: clip to the image (plus a margin) exactly
            poly = _clip_rect(poly, -2.0, -2.0, w_img + 1.0, h_img + 1.0)
            if len(poly) < 3:
                return
            lo, hi = poly.min(axis=0), poly.max(axis=0)
        x0 = max(int(math.floor(lo[0])), 0)
        y0 = max(int(math.floor(lo[1])), 0)
        x1 = min(int(math.ceil(hi[0])) + 1, w_img)
        y1 = min(int(math.ceil(hi[1])) + 1, h_img)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return  # nothing of it would survive the resampling
        h = projection @ self._pix2world[i]  # H = K [R | t] M
        level, src = self._texture_level(plane, h, 0.5 * (lo + hi), t)
        if level > 0:
            # cv2.pyrDown keeps the even pixels: level-L pixel (uL, vL) is level-0 (2^L uL, 2^L vL)
            s = float(2 ** level)
            h = h @ np.diag([s, s, 1.0])
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        roi_w, roi_h = x1 - x0, y1 - y0
        warped = cv2.warpPerspective(src, shift @ h, (roi_w, roi_h), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_REPLICATE)
        mask = np.zeros((roi_h, roi_w), np.uint8)
        pts = np.round((poly - [x0, y0]) * 16).astype(np.int32)  # 4 fractional bits
        cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_8, 4)
        cv2.copyTo(warped, mask, image[y0:y1, x0:x1])

    def _texture_level(self, plane: Plane, h: NDArray[np.float64], centre: NDArray[np.float64],
                       t: float) -> tuple[int, NDArray[np.uint8]]:
        """Pyramid level whose texel is about one image pixel at the image point ``centre``."""
        # adj(H) is H^-1 up to scale, which is all a projective map needs
        (a, b, c), (d, e, f), (g, i, j) = h.tolist()
        adj = ((e * j - f * i, c * i - b * j, b * f - c * e),
               (f * g - d * j, a * j - c * g, c * d - a * f),
               (d * i - e * g, b * g - a * i, a * e - b * d))

        def back(x: float, y: float) -> tuple[float, float]:
            w = adj[2][0] * x + adj[2][1] * y + adj[2][2]
            if abs(w) < 1e-12:
                w = 1e-12
            return ((adj[0][0] * x + adj[0][1] * y + adj[0][2]) / w, (adj[1][0] * x + adj[1][1] * y + adj[1][2]) / w)

        cx, cy = float(centre[0]), float(centre[1])
        p0, px, py = back(cx, cy), back(cx + 1.0, cy), back(cx, cy + 1.0)
        texels_per_pixel = math.sqrt(abs((px[0] - p0[0]) * (py[1] - p0[1]) - (px[1] - p0[1]) * (py[0] - p0[0])))
        level = int(math.floor(math.log2(texels_per_pixel))) if texels_per_pixel > 1.0 else 0
        if plane.screen_px is not None:  # live texture: its levels for this time, built once per t
            key = (plane.name, t)
            levels = self._live.get(key)
            if levels is None:
                levels = [plane.texture_at(t)]
                self._live[key] = levels
                if len(self._live) > _LIVE_CACHE:
                    del self._live[next(iter(self._live))]  # oldest first (insertion order)
            while len(levels) <= min(level, _MAX_LEVELS - 1) and min(levels[-1].shape[:2]) >= 16:
                levels.append(cv2.pyrDown(levels[-1]))
            level = min(level, len(levels) - 1)
            return level, levels[level]
        pyr = self._pyramids[plane.name]
        level = min(level, len(pyr) - 1)
        return level, pyr[level]

    def _distortion_maps(self, cam: CameraConfig) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """For each distorted pixel, the pinhole pixel it shows (cached per camera)."""
        if cam.name not in self._distort_maps:
            u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            und = cv2.undistortPoints(pts, cam.K, cam.dist_coeffs, P=cam.K).reshape(cam.height, cam.width, 2)
            self._distort_maps[cam.name] = (und[..., 0].astype(np.float32), und[..., 1].astype(np.float32))
        return self._distort_maps[cam.name]
