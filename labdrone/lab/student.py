"""The ``[student]`` section of the lab description: the student's webcam and session events.

The student is watched by a webcam, a camera like the drone's: pinhole intrinsics and plumb-bob
distortion (``[student.webcam]``), from which the head pose of thesis §4.4 is computed. The
neutral baseline of the facial cues is taken over the first ``neutral_s`` seconds with a face.
``events`` names the JSON-lines file where the lab server writes the session's own events
(answers, failed attempts, idle; `labdrone.estimation.session_events`), read beside the webcam.

```toml
[student]
neutral_s = 3.0                 # s of face that make the per-person neutral baseline
events = "session_events.jsonl" # optional; relative to the lab file; may not exist yet

[student.webcam]                # a 640x480 webcam with a ~56 deg horizontal field of view
width = 640
height = 480
rate_hz = 15.0
fx = 600.0
fy = 600.0
cx = 320.0
cy = 240.0
distortion = [0.0, 0.0, 0.0, 0.0, 0.0]
```
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from labdrone.config_reader import TableReader

__all__ = ["WebcamConfig", "StudentConfig", "parse_student"]


@dataclass(frozen=True)
class WebcamConfig:
    """The student's webcam: image size, frame rate, pinhole intrinsics (px), plumb-bob distortion.

    Has the fields `labdrone.perception.CameraModel.from_config` reads (``name``,
    ``render_distortion``), so the face pipeline takes it like the drone's cameras.
    """

    width: int = 640
    height: int = 480
    rate_hz: float = 15.0
    fx: float = 600.0
    fy: float = 600.0
    cx: float = 320.0
    cy: float = 240.0
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    name: str = "webcam"
    render_distortion: bool = True  # a real webcam's images are distorted as calibrated

    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        """Plumb-bob (k1, k2, p1, p2, k3), shape (5,), OpenCV order."""
        return np.array(self.distortion, dtype=float)


@dataclass(frozen=True)
class StudentConfig:
    """What the lab says about watching the student (``[student]``)."""

    webcam: WebcamConfig = field(default_factory=WebcamConfig)
    neutral_s: float = 3.0
    events: Path | None = None


def parse_student(r: TableReader) -> StudentConfig:
    """The ``[student]`` table (empty: the defaults); errors name the file, key, expected, got."""
    d = StudentConfig()
    w = r.table("webcam", required=False)
    dw = d.webcam
    width = w.int("width", dw.width, lo=16, hi=8192)
    height = w.int("height", dw.height, lo=16, hi=8192)
    webcam = WebcamConfig(
        width=width, height=height, rate_hz=w.float("rate_hz", dw.rate_hz, lo=0.0, hi=240.0, lo_open=True),
        fx=w.float("fx", dw.fx, lo=1.0), fy=w.float("fy", dw.fy, lo=1.0),
        cx=w.float("cx", float(width) / 2.0, lo=0.0, hi=float(width)),
        cy=w.float("cy", float(height) / 2.0, lo=0.0, hi=float(height)),
        distortion=w.vec("distortion", 5, list(dw.distortion), lo=-5.0, hi=5.0),  # type: ignore[arg-type]
    )
    w.finish()
    neutral_s = r.float("neutral_s", d.neutral_s, lo=0.5, hi=60.0)
    events = None
    if r.has("events"):
        events = (r.file.parent / r.str("events")).resolve()
    r.finish()
    return StudentConfig(webcam=webcam, neutral_s=neutral_s, events=events)
