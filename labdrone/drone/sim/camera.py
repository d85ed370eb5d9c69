"""The simulated cameras' image pipeline: exposure, sensor noise, motion blur, dropped and
corrupted frames, on top of `Renderer`.

A frame is *taken* when the camera's clock ticks (`FrameTicket`: capture time, true pose, angular
rate and every random draw of its faults, fixed at that moment so the flight does not depend on
which frames someone looks at) and *developed* (rendered) only when the executive asks for it:
perception always takes the newest frame, so frames nobody fetches are never rendered.

- auto-exposure drift: gain ``1 + exposure_drift * sin(2 pi t / exposure_period_s + phase)``
  times a slow per-frame wobble;
- sensor noise: Gaussian, ``noise_std`` grey levels (a bank of pre-drawn noise fields, randomly
  shifted per frame);
- rolling shutter: rows are read out over ``rolling_shutter_s`` top to bottom, so while the camera
  turns the image shears (yaw) or stretches (pitch): the affine map of `rolling_shutter_affine`
  (rotation about the optical axis is left out). The true homographies hold for the middle row
  (v = H / 2), and a frame's ``t_capture`` is the time that middle row was read;
- motion blur: a line kernel along the image motion of the centre, ``f * |omega_perp| *
  exposure_time_s`` pixels long (rotation about the optical axis is not blurred);
- corruption: from a random macroblock row down, the picture decays to 16x16 blocks slid
  sideways, as a lost H.264 slice looks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Frame
from labdrone.lab import CameraConfig

from .config import VideoConfig
from .render import Renderer

__all__ = ["FrameTicket", "CameraPipeline"]

_NOISE_BANK = 3
_NOISE_MARGIN = 32


@dataclass(frozen=True, eq=False)
class FrameTicket:
    """A frame taken but not yet developed.

    Attributes
    ----------
    t_capture, t_received : float
        Exposure and arrival time (s).
    camera : CameraId
    seq : int
    camera_to_world : ndarray (4, 4)
        True camera pose at exposure.
    omega_camera : ndarray (3,)
        True angular velocity in the camera frame (rad/s).
    gain : float
        Exposure gain.
    noise_pick : tuple
        (bank index, row shift, column shift).
    corrupt_row : int or None
        First corrupted macroblock row (pixels), or None.
    corrupt_shift : int
    """

    t_capture: float
    t_received: float
    camera: CameraId
    seq: int
    camera_to_world: NDArray[np.float64]
    omega_camera: NDArray[np.float64]
    gain: float
    noise_pick: tuple[int, int, int]
    corrupt_row: int | None
    corrupt_shift: int


class CameraPipeline:
    """Takes and develops the frames of one camera."""

    def __init__(self, camera: CameraConfig, video: VideoConfig, renderer: Renderer, rng: np.random.Generator) -> None:
        self.camera = camera
        self.video = video
        self.renderer = renderer
        self.id = CameraId(camera.name)
        self._rng = rng
        self._phase = float(rng.uniform(0, 2 * math.pi))
        h, w = camera.height + _NOISE_MARGIN, camera.width + _NOISE_MARGIN
        self._noise = [np.clip(np.rint(rng.standard_normal((h, w)) * video.noise_std), -127, 127).astype(np.int16)
                       for _ in range(_NOISE_BANK)]
        self.seq = 0

    def take(self, t_capture: float, t_received: float, camera_to_world: NDArray[np.float64],
             omega_body: NDArray[np.float64], camera_to_body: NDArray[np.float64]) -> FrameTicket:
        """Freeze everything random about the frame exposed at ``t_capture``."""
        v = self.video
        r = self._rng.random(5)
        gain = 1.0 + v.exposure_drift * math.sin(2 * math.pi * t_capture / v.exposure_period_s + self._phase)
        gain *= 1.0 + 0.01 * (r[0] - 0.5)
        pick = (int(r[1] * _NOISE_BANK) % _NOISE_BANK, int(r[2] * _NOISE_MARGIN), int(r[3] * _NOISE_MARGIN))
        corrupt_row = None
        shift = 0
        if r[4] < v.corrupt_probability:
            rows = max(1, self.camera.height // 16)
            corrupt_row = 16 * int(self._rng.integers(0, rows))
            shift = int(self._rng.integers(-48, 49))
        omega_camera = camera_to_body[:3, :3].T @ np.asarray(omega_body, dtype=float)
        self.seq += 1
        return FrameTicket(t_capture=t_capture, t_received=t_received, camera=self.id, seq=self.seq,
                           camera_to_world=np.array(camera_to_world, dtype=float), omega_camera=omega_camera,
                           gain=gain, noise_pick=pick, corrupt_row=corrupt_row, corrupt_shift=shift)

    def develop(self, ticket: FrameTicket) -> Frame:
        """Render the ticket's frame with all its effects."""
        cam, v = self.camera, self.video
        img = self.renderer.render(cam.name, ticket.camera_to_world, t=ticket.t_capture)
        shear = self.rolling_shutter_affine(ticket.omega_camera)
        if shear is not None:
            img = cv2.warpAffine(img, shear, (cam.width, cam.height), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_REPLICATE)
        img = self._blur(img, ticket.omega_camera)
        bank, dy, dx = ticket.noise_pick
        noise = self._noise[bank][dy:dy + cam.height, dx:dx + cam.width]
        # gain, then noise added in int16 and saturated back to uint8 (cv2 arithmetic: fast)
        scaled = cv2.convertScaleAbs(img, alpha=ticket.gain)
        img = cv2.add(scaled.astype(np.int16), noise, dtype=cv2.CV_8U)
        if ticket.corrupt_row is not None:
            img = self._corrupt(img, ticket.corrupt_row, ticket.corrupt_shift)
        return Frame(t_capture=ticket.t_capture, t_received=ticket.t_received, camera=ticket.camera,
                     seq=ticket.seq, image=img)

    def rolling_shutter_affine(self, omega_camera: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """(2, 3) affine map, pinhole image -> rolling-shutter image, or None if under 0.25 px.

        A static point's image moves at (du, dv)/dt = (-f w_y, f w_x) near the centre (camera
        frame rates w, rad/s); row v is read ``rolling_shutter_s * (v - H / 2) / H`` after the
        middle row (read at ``t_capture``), so it is displaced by that velocity times that delay;
        the middle row is left in place whatever the principal point ``cy``.
        """
        tr = self.video.rolling_shutter_s
        cam = self.camera
        su = -cam.fx * float(omega_camera[1]) * tr / cam.height  # px of u per row
        sv = cam.fy * float(omega_camera[0]) * tr / cam.height  # px of v per row
        if max(abs(su), abs(sv)) * cam.height / 2 < 0.25:
            return None
        v_mid = cam.height / 2.0  # the row read at t_capture
        return np.array([[1.0, su, -su * v_mid], [0.0, 1.0 + sv, -sv * v_mid]])

    def blur_length(self, omega_camera: NDArray[np.float64]) -> float:
        """Motion-blur length (px) for a camera-frame angular velocity (rad/s)."""
        f = 0.5 * (self.camera.fx + self.camera.fy)
        return f * math.hypot(float(omega_camera[0]), float(omega_camera[1])) * self.video.exposure_time_s

    def _blur(self, img: NDArray[np.uint8], omega_camera: NDArray[np.float64]) -> NDArray[np.uint8]:
        length = self.blur_length(omega_camera)
        if length < 1.5:
            return img
        # rotation about camera y moves the image along u, about camera x along v
        direction = math.atan2(-float(omega_camera[0]), float(omega_camera[1]))
        k = int(min(math.ceil(length), 41)) | 1
        kernel = np.zeros((k, k), np.float32)
        c = k // 2
        dx, dy = math.cos(direction), math.sin(direction)
        half = min(length, k - 1) / 2.0
        cv2.line(kernel, (int(round(c - dx * half)), int(round(c - dy * half))),
                 (int(round(c + dx * half)), int(round(c + dy * half))), 1.0, 1, cv2.LINE_AA)
        kernel /= kernel.sum()
        return cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REPLICATE)

    @staticmethod
    def _corrupt(img: NDArray[np.uint8], row: int, shift: int) -> NDArray[np.uint8]:
        out = img.copy()
        band = out[row:]
        h, w = band.shape
        hb, wb = max(1, h // 16), max(1, w // 16)
        blocks = cv2.resize(band[:hb * 16, :wb * 16], (wb, hb), interpolation=cv2.INTER_AREA)
        smear = cv2.resize(blocks, (wb * 16, hb * 16), interpolation=cv2.INTER_NEAREST)
        band[:hb * 16, :wb * 16] = np.roll(smear, shift, axis=1)
        return out
