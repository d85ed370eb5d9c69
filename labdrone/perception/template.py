"""Rectified frontal templates of planar objects (thesis §3.7.2, Fig. 3.7-3.8).

A `Template` is a grayscale image of the object seen frontally plus its physical size. Template
pixel coordinates have pixel centres at integers; the object occupies the rectangle from
(-0.5, -0.5) to (width_px - 0.5, height_px - 0.5). The object frame (see ``homography_pose``) has
its origin at the centre of the object, x right and y down in the template, z into the object.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import check_points2d

__all__ = [
    "Template",
    "make_template",
    "to_gray",
    "check_image",
    "save_template",
    "load_template",
    "template_from_config",
]


def check_image(name: str, image: Any) -> NDArray[np.uint8]:
    """``image`` as a uint8 (H, W) or (H, W, 3) array; raise ValueError naming ``name`` otherwise."""
    a = np.asarray(image)
    if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))):
        raise ValueError(
            f"{name} must be a uint8 (H, W) grayscale or (H, W, 3) BGR image; got dtype {a.dtype}, shape {a.shape}"
        )
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise ValueError(f"{name} is too small: shape {a.shape}")
    return a


def to_gray(image: Any, *, name: str = "image") -> NDArray[np.uint8]:
    """uint8 (H, W) grayscale of a uint8 grayscale or BGR(A) image (no copy when already gray)."""
    a = check_image(name, image)
    if a.ndim == 2:
        return a
    if a.shape[2] == 1:
        return a[:, :, 0]
    code = cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    return cv2.cvtColor(a, code)


def _check_size_m(size_m: Any) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in size_m)
    except (TypeError, ValueError):
        raise ValueError(f"size_m must be (width, height) in metres; got {size_m!r}") from None
    if not (math.isfinite(w) and math.isfinite(h) and w > 0.0 and h > 0.0):
        raise ValueError(f"size_m must be two positive lengths (m); got {size_m!r}")
    return w, h


@dataclass(frozen=True, eq=False)
class Template:
    """A rectified frontal image of a planar object and its physical size.

    Attributes
    ----------
    image : ndarray (h_px, w_px) uint8
        Grayscale frontal view; the object fills the whole image.
    size_m : tuple of float
        (width, height) of the object (m), matching the image's full extent.
    name : str
        The object's name (instrument, "landing_pad"), for messages.
    mask : ndarray (h_px, w_px) uint8 or None
        Where the object's appearance is fixed (non-zero) and where it changes (0): an
        instrument's screen, a display. ECC, the verification correlation and SIFT ignore the
        masked-out pixels. None: every pixel is fixed.
    """

    image: NDArray[np.uint8] = field(repr=False)
    size_m: tuple[float, float]
    name: str = "object"
    mask: NDArray[np.uint8] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        gray = np.ascontiguousarray(to_gray(self.image, name=f"Template({self.name}).image"))
        if gray.shape[0] < 8 or gray.shape[1] < 8:
            raise ValueError(f"Template({self.name}).image must be at least 8x8 px; got {gray.shape}")
        gray.setflags(write=False)
        object.__setattr__(self, "image", gray)
        object.__setattr__(self, "size_m", _check_size_m(self.size_m))
        if self.mask is not None:
            m = np.asarray(self.mask)
            if m.shape != gray.shape:
                raise ValueError(
                    f"Template({self.name}).mask must have the image's shape {gray.shape}; got {m.shape}"
                )
            m = np.where(m > 0, 255, 0).astype(np.uint8)
            if m.mean() < 255 * 0.3:
                raise ValueError(f"Template({self.name}).mask keeps less than 30 % of the template")
            m.setflags(write=False)
            object.__setattr__(self, "mask", m)

    def with_dynamic_region(self, u0: int, v0: int, u1: int, v1: int) -> "Template":
        """A copy whose rectangle [u0, u1) x [v0, v1) (template px) is masked out (a screen)."""
        m = np.full(self.image.shape, 255, np.uint8) if self.mask is None else self.mask.copy()
        m[max(0, v0) : max(0, v1), max(0, u0) : max(0, u1)] = 0
        return Template(self.image, self.size_m, self.name, m)

    @property
    def width_px(self) -> int:
        return int(self.image.shape[1])

    @property
    def height_px(self) -> int:
        return int(self.image.shape[0])

    @property
    def px_per_m(self) -> tuple[float, float]:
        """(x, y) resolution of the template (px/m)."""
        return self.width_px / self.size_m[0], self.height_px / self.size_m[1]

    @property
    def template_to_object(self) -> NDArray[np.float64]:
        """(3, 3) affine map of template pixels (u, v, 1) to object-plane points (X, Y, 1) in m."""
        sx, sy = self.px_per_m
        return np.array(
            [[1.0 / sx, 0.0, (0.5 / sx) - self.size_m[0] / 2.0],
             [0.0, 1.0 / sy, (0.5 / sy) - self.size_m[1] / 2.0],
             [0.0, 0.0, 1.0]]
        )

    @property
    def object_to_template(self) -> NDArray[np.float64]:
        """(3, 3) inverse of `template_to_object`: object-plane (X, Y, 1) m to template pixels."""
        sx, sy = self.px_per_m
        return np.array(
            [[sx, 0.0, sx * self.size_m[0] / 2.0 - 0.5],
             [0.0, sy, sy * self.size_m[1] / 2.0 - 0.5],
             [0.0, 0.0, 1.0]]
        )

    @property
    def corners_px(self) -> NDArray[np.float64]:
        """(4, 2) outer corners in template pixels: top-left, top-right, bottom-right, bottom-left."""
        w, h = self.width_px - 0.5, self.height_px - 0.5
        return np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])

    @property
    def corners_object(self) -> NDArray[np.float64]:
        """(4, 3) outer corners in the object frame (m, z = 0), same order as `corners_px`."""
        w, h = self.size_m[0] / 2.0, self.size_m[1] / 2.0
        return np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])

    def resized(self, width_px: int) -> "Template":
        """The same object at another resolution (aspect kept; INTER_AREA when shrinking)."""
        width_px = int(width_px)
        height_px = max(8, int(round(width_px * self.height_px / self.width_px)))
        if width_px < 8:
            raise ValueError(f"Template.resized: width_px must be >= 8; got {width_px}")
        interp = cv2.INTER_AREA if width_px < self.width_px else cv2.INTER_LINEAR
        img = cv2.resize(self.image, (width_px, height_px), interpolation=interp)
        mask = None
        if self.mask is not None:
            mask = cv2.resize(self.mask, (width_px, height_px), interpolation=cv2.INTER_AREA)
            mask = np.where(mask == 255, 255, 0).astype(np.uint8)  # a pixel touching the region is out
        return Template(img, self.size_m, self.name, mask)


def make_template(
    image: Any,
    corners: Any,
    size_m: Any,
    *,
    px_per_m: float | None = None,
    max_width_px: int = 800,
    name: str = "object",
) -> Template:
    """Rectify a photograph of a planar object into a frontal `Template` (thesis Fig. 3.7-3.8).

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3) uint8
        The photograph (grayscale or BGR).
    corners : array_like (4, 2)
        The object's outer corners in the photograph (px): top-left, top-right, bottom-right,
        bottom-left as seen on the object (clockwise in the image).
    size_m : (float, float)
        The object's physical (width, height) (m).
    px_per_m : float, optional
        Template resolution (px/m). By default the resolution the photograph offers: the longest
        corner-to-corner edge in pixels over its physical length, capped by ``max_width_px``.
    max_width_px : int
        Upper bound on the template width (px) when ``px_per_m`` is not given.
    name : str
        The object's name.

    Returns
    -------
    Template
    """
    gray = to_gray(image, name="make_template image")
    c = check_points2d("corners", corners)
    if c.shape != (4, 2):
        raise ValueError(f"corners must be 4 points (top-left, top-right, bottom-right, bottom-left); got {len(c)}")
    w_m, h_m = _check_size_m(size_m)
    # Convexity and orientation: the cross products of consecutive edges must all be > 0 (clockwise
    # in image coordinates, y down).
    edges = np.roll(c, -1, axis=0) - c
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if not np.all(cross > 0.0):
        raise ValueError(
            "corners must form a convex quadrilateral in the order top-left, top-right, bottom-right, "
            f"bottom-left (clockwise in the image); got {c.tolist()}"
        )
    if px_per_m is None:
        lengths = np.linalg.norm(edges, axis=1)
        res = max(max(lengths[0], lengths[2]) / w_m, max(lengths[1], lengths[3]) / h_m)
        res = min(res, max_width_px / w_m)
    else:
        res = float(px_per_m)
        if not math.isfinite(res) or res <= 0.0:
            raise ValueError(f"px_per_m must be a positive number (px/m); got {px_per_m!r}")
    w_px = max(8, int(round(w_m * res)))
    h_px = max(8, int(round(h_m * res)))
    dst = np.array([[-0.5, -0.5], [w_px - 0.5, -0.5], [w_px - 0.5, h_px - 0.5], [-0.5, h_px - 0.5]])
    # photo -> template; remap works on pixel centres, so the corner convention is consistent.
    h = cv2.getPerspectiveTransform(c.astype(np.float32), dst.astype(np.float32))
    rectified = cv2.warpPerspective(gray, h, (w_px, h_px), flags=cv2.INTER_AREA if res < 1 else cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE)
    return Template(rectified, (w_m, h_m), name)


def save_template(template: Template, path: str | Path) -> tuple[Path, Path]:
    """Write the template as ``path`` (PNG) plus ``path`` with suffix ``.json`` (size, name).

    Returns the (png, json) paths written.
    """
    png = Path(path)
    if png.suffix.lower() != ".png":
        png = png.with_suffix(".png")
    meta = png.with_suffix(".json")
    if not cv2.imwrite(str(png), template.image):
        raise OSError(f"save_template: could not write {png}")
    meta.write_text(
        json.dumps({"image": png.name, "size_m": list(template.size_m), "name": template.name}, indent=2) + "\n"
    )
    return png, meta


def load_template(path: str | Path, *, size_m: Any = None, name: str | None = None) -> Template:
    """Read a template: a ``.json`` written by `save_template`, or a PNG with its sidecar ``.json``,
    or a bare image when ``size_m`` (m) is given (e.g. from the lab description)."""
    p = Path(path)
    meta_path = p if p.suffix.lower() == ".json" else p.with_suffix(".json")
    meta: dict[str, Any] = {}
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"load_template: {meta_path} is not valid JSON: {exc}") from None
    image_path = meta_path.parent / meta["image"] if p.suffix.lower() == ".json" and "image" in meta else p
    if not image_path.exists():
        raise FileNotFoundError(f"load_template: no image at {image_path}")
    img = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"load_template: {image_path} is not a readable image")
    size = size_m if size_m is not None else meta.get("size_m")
    if size is None:
        raise ValueError(f"load_template: {image_path} has no sidecar {meta_path.name}; pass size_m=(w, h) in m")
    return Template(img, size, name or meta.get("name") or image_path.stem)


def template_from_config(cfg: Any) -> Template:
    """The template of a lab description object: an instrument (``template``, ``width_m``,
    ``height_m``, ``name``, optional ``screen_px`` (u0, v0, u1, v1) masked out as a live display)
    or the landing pad (``template``, square ``size_m``)."""
    path = getattr(cfg, "template", None)
    if path is None:
        raise ValueError(f"template_from_config: {type(cfg).__name__} has no 'template' image path")
    if hasattr(cfg, "width_m") and hasattr(cfg, "height_m"):
        size = (cfg.width_m, cfg.height_m)
        name = getattr(cfg, "name", Path(path).stem)
    elif hasattr(cfg, "size_m"):
        s = cfg.size_m
        size = (s, s) if np.ndim(s) == 0 else tuple(s)
        name = getattr(cfg, "name", "landing_pad")
    else:
        raise ValueError(
            f"template_from_config: {type(cfg).__name__} has neither width_m/height_m nor size_m"
        )
    template = load_template(path, size_m=size, name=name)
    screen = getattr(cfg, "screen_px", None)
    if screen is not None:
        template = template.with_dynamic_region(*(int(v) for v in screen))
    return template
