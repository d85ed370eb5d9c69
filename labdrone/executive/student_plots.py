"""Plots and annotated video of `labdrone affect` (thesis Figs. 4.15-4.20).

`plot_affect` takes the per-frame rows of ``labdrone affect`` (`affect_command._row`) and draws,
like the thesis: for the yaw, pitch and head-speed evidences the raw signal and its window mean
above the evidence's masses (Figs. 4.15-4.17), the smile and AU4 detections above theirs
(Figs. 4.18-4.19), and the fused masses above the decisions (Fig. 4.20). Matplotlib's Agg
backend, no display. `VideoAnnotator` writes the frames with the landmarks, the head pose's axes
and the state drawn, H.264 through PyAV.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_affect", "VideoAnnotator"]

_STATES = ("flow", "bored", "frustrated", "confused", "delighted")
_COLOURS = {"flow": "#2ca02c", "bored": "#7f7f7f", "frustrated": "#d62728", "confused": "#ff7f0e",
            "delighted": "#9467bd", "Ω": "#1f77b4"}


def _series(rows: list[dict[str, Any]], key: str, scale: float = 1.0) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) * scale for r in rows])


def _mass_keys(rows: list[dict[str, Any]], prefix: str) -> list[str]:
    keys: dict[str, None] = {}
    for r in rows:
        keys.update({k: None for k in r if k.startswith(prefix)})
    return list(keys)


def _mass_panel(ax: Any, t: np.ndarray, rows: list[dict[str, Any]], evidence: str) -> None:
    prefix = f"m_{evidence}["
    for key in _mass_keys(rows, prefix):
        label = key[len(prefix):-1]
        m = np.array([float(r.get(key) or 0.0) for r in rows])
        if m.max(initial=0.0) < 0.05 and label != "Ω":  # sets that never carry mass clutter the legend
            continue
        single = label.strip("{}")
        ax.plot(t, m, label=f"m({label})", color=_COLOURS.get(single, None), lw=1.2)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("mass")
    ax.set_xlabel("t (s)")
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax.grid(alpha=0.3)


def plot_affect(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Write Figs. 4.15-4.20 for ``rows`` into ``out`` (created); returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    t = _series(rows, "t")
    deg = 180.0 / math.pi
    written: list[Path] = []
    signals = [
        ("fig_4_15_yaw.png", "yaw", "yaw Ψ (deg)", [("yaw", deg, "raw"), ("yaw_mean", deg, "window mean"),
                                                      ("truth_yaw", deg, "truth")]),
        ("fig_4_16_pitch.png", "pitch", "pitch Θ (deg, + down)", [("pitch", deg, "raw"), ("pitch_mean", deg, "window mean"),
                                                                   ("truth_pitch", deg, "truth")]),
        ("fig_4_17_speed.png", "speed", "head rotation speed V_r (deg/s)", [("v_r", deg, "raw"),
                                                                            ("v_r_mean", deg, "window mean")]),
        ("fig_4_18_smile.png", "smile", "smile", [("smile_score", 1.0, "score (IOD)"), ("smile", 1.0, "detected"),
                                                   ("truth_smile", 1.0, "truth intensity")]),
        ("fig_4_19_au4.png", "au4", "AU4 (brow lowerer)", [("au4_score", 1.0, "score (IOD)"), ("au4", 1.0, "detected"),
                                                           ("truth_au4", 1.0, "truth intensity")]),
    ]
    for name, evidence, ylabel, curves in signals:
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        for key, scale, label in curves:
            y = _series(rows, key, scale)
            if np.isfinite(y).any():
                top.plot(t, y, label=label, lw=1.0 if label == "raw" else 1.6)
        top.set_ylabel(ylabel)
        top.legend(loc="upper right", fontsize=8)
        top.grid(alpha=0.3)
        _mass_panel(bottom, t, rows, evidence)
        fig.suptitle(f"{ylabel}: signal and its mass function")
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    _mass_panel(top, t, rows, "fused")
    top.set_xlabel("")
    top.set_title(f"fused masses (conflict to Ω by Yager's rule); mean conflict "
                  f"{np.nanmean(_series(rows, 'conflict')):.2f}")
    codes = {s: i for i, s in enumerate(_STATES)}
    d = np.array([codes.get(r["decision"], -1) for r in rows], dtype=float)
    for s, i in codes.items():
        sel = d == i
        bottom.scatter(t[sel], d[sel], s=4, color=_COLOURS[s], label=s)
    sel = d < 0
    bottom.scatter(t[sel], d[sel], s=4, color="#bbbbbb", label="no decision")
    bottom.set_yticks([-1, *codes.values()], ["none", *_STATES], fontsize=7)
    bottom.set_xlabel("t (s)")
    fig.tight_layout()
    path = out / "fig_4_20_fusion.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


class VideoAnnotator:
    """Frames with landmarks, head-pose axes and the state, written as H.264 (PyAV)."""

    def __init__(self, path: str | Path, camera: Any, *, fps: float) -> None:
        import av

        self.path = Path(path)
        if self.path.suffix not in (".mp4", ".mkv", ".mov"):
            raise ValueError(f"--video {path}: expected a .mp4, .mkv or .mov file")
        self.camera = camera
        self._av = av
        self._container = av.open(str(self.path), "w")
        self._stream = self._container.add_stream("libx264", rate=int(round(fps)))
        self._stream.width, self._stream.height = camera.width, camera.height
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": "23", "preset": "veryfast"}

    def add(self, image: np.ndarray, step: Any) -> None:
        import cv2

        img = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        cues = step.cues
        if cues.landmarks is not None:
            for x, y in np.asarray(cues.landmarks):
                cv2.circle(img, (int(round(x)), int(round(y))), 1, (0, 255, 0), -1, cv2.LINE_AA)
        if cues.pose is not None:
            axes = np.float64([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]])
            h = cues.pose.head_to_camera
            pts = (h[:3, :3] @ axes.T).T + h[:3, 3]
            px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.camera.K, self.camera.distortion)
            o, *ends = [tuple(int(round(v)) for v in p.ravel()) for p in px]
            for end, colour in zip(ends, ((0, 0, 255), (0, 255, 0), (255, 0, 0))):
                cv2.line(img, o, end, colour, 2, cv2.LINE_AA)
        r = step.result
        text = f"t {step.t:6.1f} s  {r.decision or 'no decision'}"
        if cues.pose is not None:
            text += f"  yaw {math.degrees(cues.pose.yaw):+.0f}  pitch {math.degrees(cues.pose.pitch):+.0f}"
        text += ("  AU4" if cues.au4 else "") + ("  smile" if cues.smile else "")
        cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        frame = self._av.VideoFrame.from_ndarray(img, format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
