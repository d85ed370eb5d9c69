"""Generate the default lab's images: room textures, instrument panels, landing pad, teacher.

The PNGs under ``labdrone/trees/assets/`` are this module's output and can be regenerated
exactly (seeded, OpenCV drawing only)::

    python -m labdrone.drone.sim.assets            # rewrite labdrone/trees/assets/*.png
    python -m labdrone.drone.sim.assets --check    # exit 1 if the shipped files differ

All images are 8-bit grayscale, with grey levels 1..255 (0 never occurs, so a test can tell an
unpainted pixel). Walls and floor carry multi-scale texture (posters, cabinets,
speckled floor tiles) so visual tracking has corners to follow, with deliberately plain regions
(a door, a fresh grey floor patch) where optical flow and the SLAM sensor model lose texture. The
instrument panels have screens, knobs, buttons and labels; the oscilloscope's screen rectangle is
`OSCILLOSCOPE_SCREEN_PX` (the simulator draws the live trace there). The teacher is cropped from
scikit-image's ``astronaut`` photograph (public domain, NASA).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from .world import draw_trace

__all__ = [
    "ASSET_DIR",
    "OSCILLOSCOPE_SCREEN_PX",
    "generate_assets",
    "wall_texture",
    "floor_texture",
    "ceiling_texture",
    "oscilloscope_panel",
    "multimeter_panel",
    "signal_generator_panel",
    "pad_pattern",
    "teacher_image",
]

ASSET_DIR = Path(__file__).resolve().parents[2] / "trees" / "assets"
OSCILLOSCOPE_SCREEN_PX = (40, 40, 300, 230)  # u0, v0, u1, v1 in oscilloscope.png
_FONT = cv2.FONT_HERSHEY_SIMPLEX

Image = NDArray[np.uint8]


def _noise(rng: np.random.Generator, shape: tuple[int, int], scales: tuple[float, ...],
           weights: tuple[float, ...]) -> NDArray[np.float64]:
    """Sum of Gaussian-blurred white noise at several scales (px), each normalised to unit std."""
    out = np.zeros(shape)
    for s, w in zip(scales, weights):
        n = rng.standard_normal(shape)
        if s > 0.5:
            n = cv2.GaussianBlur(n, (0, 0), s)
        out += w * n / (n.std() + 1e-12)
    return out


def _text(img: NDArray[np.float64], text: str, org: tuple[int, int], scale: float, value: float,
          thickness: int) -> None:
    """putText on a float image (OpenCV draws text on 8-bit images only)."""
    mask = np.zeros(img.shape, np.uint8)
    cv2.putText(mask, text, org, _FONT, scale, 255, thickness, cv2.LINE_AA)
    a = mask.astype(np.float64) / 255.0
    img[:] = (1.0 - a) * img + a * value


def _to_u8(x: NDArray[np.float64]) -> Image:
    # grey level 0 is left out of every asset: in a rendered image it means "nothing drawn here"
    return np.clip(np.rint(x), 1, 255).astype(np.uint8)


def wall_texture(seed: int = 1, *, px_per_m: int = 96, perimeter_m: float = 28.0, height_m: float = 3.0) -> Image:
    """The wall strip (H, W), unrolled along the room's perimeter; posters, cabinets, a door."""
    rng = np.random.default_rng(seed)
    h, w = int(height_m * px_per_m), int(perimeter_m * px_per_m)
    img = 150.0 + _noise(rng, (h, w), (40.0, 6.0, 1.0), (14.0, 8.0, 5.0))
    # skirting board and a dado rail give long horizontal edges
    img[h - int(0.1 * px_per_m):, :] = 70.0 + _noise(rng, (int(0.1 * px_per_m), w), (2.0,), (6.0,))
    img[int(h * 0.55):int(h * 0.55) + 4, :] = 95.0
    x = 0
    while x < w - 60:
        kind = rng.integers(0, 5)
        pw = int(rng.uniform(0.5, 1.4) * px_per_m)
        ph = int(rng.uniform(0.4, 0.9) * px_per_m)
        top = int(rng.uniform(0.5, 1.3) * px_per_m)
        if kind == 0 and x + int(0.9 * px_per_m) < w:  # a plain door: the featureless region
            dw, dh = int(0.9 * px_per_m), int(2.05 * px_per_m)
            img[h - dh:h, x:x + dw] = 205.0 + _noise(rng, (dh, dw), (30.0,), (1.5,))
            cv2.rectangle(img, (x, h - dh), (x + dw - 1, h - 1), 60.0, 5)
            cv2.circle(img, (x + dw - 18, h - dh // 2), 6, 50.0, -1)
            x += dw + int(rng.uniform(0.3, 0.8) * px_per_m)
            continue
        pw = min(pw, w - x - 1)
        poster = rng.uniform(30, 230) + _noise(rng, (ph, pw), (12.0, 3.0), (30.0, 20.0))
        for _ in range(int(rng.integers(3, 9))):  # shapes on the poster
            c = (int(rng.uniform(0, pw)), int(rng.uniform(0, ph)))
            col = float(rng.uniform(0, 255))
            if rng.random() < 0.5:
                cv2.circle(poster, c, int(rng.uniform(4, ph / 3)), col, -1)
            else:
                d = (int(rng.uniform(5, pw / 2)), int(rng.uniform(5, ph / 2)))
                cv2.rectangle(poster, c, (c[0] + d[0], c[1] + d[1]), col, -1)
        for k in range(int(rng.integers(1, 4))):
            _text(poster, f"LAB {int(rng.integers(100, 999))}", (6, 20 + 22 * k), 0.6,
                        float(rng.choice([10.0, 245.0])), 2)
        img[top:top + ph, x:x + pw] = poster
        cv2.rectangle(img, (x, top), (x + pw - 1, top + ph - 1), 20.0, 2)
        x += pw + int(rng.uniform(0.2, 0.7) * px_per_m)
    return _to_u8(img)


def floor_texture(seed: int = 2, *, size_px: tuple[int, int] = (1024, 768)) -> Image:
    """Speckled floor tiles (W, H = size_px), with one plain freshly painted patch (no flow)."""
    rng = np.random.default_rng(seed)
    w, h = size_px
    img = 120.0 + _noise(rng, (h, w), (25.0, 3.0, 0.8), (10.0, 10.0, 12.0))
    tile = 64
    for y in range(0, h, tile):
        for x in range(0, w, tile):
            img[y:y + tile, x:x + tile] += rng.uniform(-18, 18)
    img[::tile, :] = 60.0
    img[:, ::tile] = 60.0
    for _ in range(120):  # scuffs and dirt
        c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        cv2.ellipse(img, c, (int(rng.uniform(3, 14)), int(rng.uniform(2, 6))), float(rng.uniform(0, 180)),
                    0, 360, float(rng.uniform(40, 200)), -1)
    # the plain patch: a quarter of the floor's width, near the far side (see lab.toml)
    img[int(0.1 * h):int(0.45 * h), int(0.55 * w):int(0.8 * w)] = 172.0
    return _to_u8(img)


def ceiling_texture(seed: int = 3, *, size_px: tuple[int, int] = (512, 384)) -> Image:
    """Suspended-ceiling tiles with light panels."""
    rng = np.random.default_rng(seed)
    w, h = size_px
    img = 200.0 + _noise(rng, (h, w), (2.0,), (6.0,))
    img[::24, :] = 150.0
    img[:, ::24] = 150.0
    for y in range(24, h - 48, 96):
        for x in range(24, w - 48, 120):
            img[y:y + 24, x:x + 48] = 250.0
    return _to_u8(img)


def _knob(img: NDArray[np.float64], c: tuple[int, int], r: int, angle: float) -> None:
    cv2.circle(img, c, r, 40.0, -1)
    cv2.circle(img, c, r, 15.0, 2)
    tip = (int(c[0] + 0.8 * r * np.cos(angle)), int(c[1] - 0.8 * r * np.sin(angle)))
    cv2.line(img, c, tip, 230.0, 2)


def oscilloscope_panel() -> Image:
    """Oscilloscope front panel, 480 x 300 px (for a 0.40 x 0.25 m panel)."""
    img = np.full((300, 480), 175.0)
    cv2.rectangle(img, (0, 0), (479, 299), 70.0, 6)
    u0, v0, u1, v1 = OSCILLOSCOPE_SCREEN_PX
    cv2.rectangle(img, (u0 - 6, v0 - 6), (u1 + 6, v1 + 6), 50.0, -1)
    for i in range(4):
        _knob(img, (350 + 60 * (i % 2), 70 + 55 * (i // 2)), 18 + 4 * (i % 2), 0.6 + 1.1 * i)
    for i in range(6):
        cv2.rectangle(img, (330 + 22 * i, 190), (346 + 22 * i, 204), 90.0 + 25 * (i % 3), -1)
    for i in range(3):
        cv2.circle(img, (345 + 50 * i, 255), 10, 30.0, -1)
        cv2.circle(img, (345 + 50 * i, 255), 4, 200.0, -1)
    _text(img, "SCOPE 2CH", (40, 270), 0.8, 20.0, 2)
    _text(img, "CH1  CH2  EXT", (325, 232), 0.45, 20.0, 1)
    out = _to_u8(img)
    return draw_trace(out, OSCILLOSCOPE_SCREEN_PX, t=0.0)


def multimeter_panel() -> Image:
    """Bench multimeter front panel, 440 x 200 px (for a 0.26 x 0.12 m panel)."""
    img = np.full((200, 440), 60.0)
    cv2.rectangle(img, (0, 0), (439, 199), 20.0, 6)
    cv2.rectangle(img, (24, 24), (250, 100), 190.0, -1)  # LCD
    _text(img, "12.345", (36, 86), 1.8, 30.0, 4)
    _text(img, "VDC", (200, 96), 0.5, 30.0, 1)
    for i in range(8):
        x, y = 30 + 52 * (i % 4), 125 + 40 * (i // 4)
        cv2.rectangle(img, (x, y), (x + 40, y + 25), 150.0 + 30 * (i % 2), -1)
    _knob(img, (340, 90), 52, 2.2)
    for i in range(4):
        cv2.circle(img, (290 + 40 * i, 175), 11, [200.0, 30.0, 200.0, 120.0][i], -1)
    _text(img, "DMM", (360, 30), 0.7, 230.0, 2)
    return _to_u8(img)


def signal_generator_panel() -> Image:
    """Function generator front panel, 480 x 220 px (for a 0.33 x 0.15 m panel)."""
    img = np.full((220, 480), 200.0)
    cv2.rectangle(img, (0, 0), (479, 219), 90.0, 6)
    cv2.rectangle(img, (24, 24), (260, 84), 30.0, -1)
    _text(img, "1.000 kHz", (34, 68), 1.1, 220.0, 2)
    for i, label in enumerate(("SIN", "SQR", "TRI", "PLS")):
        cv2.rectangle(img, (24 + 60 * i, 110), (74 + 60 * i, 140), 110.0, -1)
        _text(img, label, (30 + 60 * i, 131), 0.5, 245.0, 1)
    _knob(img, (340, 80), 45, 0.9)
    _knob(img, (430, 60), 22, 2.9)
    cv2.circle(img, (420, 170), 13, 20.0, -1)
    cv2.circle(img, (420, 170), 5, 210.0, -1)
    _text(img, "OUTPUT", (380, 205), 0.45, 20.0, 1)
    _text(img, "FUNC GEN", (24, 190), 0.8, 40.0, 2)
    return _to_u8(img)


def pad_pattern() -> Image:
    """Landing pad, 512 x 512 px: a ring, an "H" and an orientation mark at the top (nose side)."""
    img = np.full((512, 512), 235.0)
    cv2.rectangle(img, (8, 8), (503, 503), 20.0, 16)
    cv2.circle(img, (256, 256), 200, 20.0, 28)
    cv2.rectangle(img, (166, 146), (206, 366), 20.0, -1)
    cv2.rectangle(img, (306, 146), (346, 366), 20.0, -1)
    cv2.rectangle(img, (166, 236), (346, 276), 20.0, -1)
    tri = np.array([[256, 30], [226, 70], [286, 70]], np.int32)
    cv2.fillConvexPoly(img, tri, 20.0)
    for c in ((60, 60), (452, 452)):  # asymmetric corner squares fix the in-plane rotation
        cv2.rectangle(img, (c[0] - 22, c[1] - 22), (c[0] + 22, c[1] + 22), 20.0, -1)
    cv2.rectangle(img, (430, 38), (474, 82), 20.0, 4)
    return _to_u8(img)


def teacher_image() -> Image:
    """Head and shoulders of scikit-image's ``astronaut`` (grayscale), 260 x 300 px."""
    from skimage import data

    rgb = data.astronaut()
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(np.maximum(gray[0:300, 110:370], 1))


def _all_assets() -> dict[str, Image]:
    return {
        "wall.png": wall_texture(),
        "floor.png": floor_texture(),
        "ceiling.png": ceiling_texture(),
        "oscilloscope.png": oscilloscope_panel(),
        "multimeter.png": multimeter_panel(),
        "signal_generator.png": signal_generator_panel(),
        "pad.png": pad_pattern(),
        "teacher.png": teacher_image(),
    }


def generate_assets(directory: Path = ASSET_DIR, *, check: bool = False) -> list[str]:
    """Write (or with ``check`` compare) every asset; returns the names that differ/were written."""
    directory.mkdir(parents=True, exist_ok=True)
    changed = []
    for name, img in _all_assets().items():
        path = directory / name
        old = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
        if old is None or old.shape != img.shape or not np.array_equal(old, img):
            changed.append(name)
            if not check:
                cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare with the shipped files")
    parser.add_argument("--dir", type=Path, default=ASSET_DIR)
    args = parser.parse_args(argv)
    changed = generate_assets(args.dir, check=args.check)
    for name in changed:
        print(("differs: " if args.check else "wrote: ") + str(args.dir / name))
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
