"""``labdrone report``'s teacher-call page: the face servo against time (thesis Fig. 4.21).

From a record's ``teacher.npz`` / ``teacher.json`` (`labdrone.executive.teacher_record`),
`plot_teacher_call` draws ``teacher.png``: for each call, the camera-face distance (estimate,
truth, the stand-off and its tolerance band), the centring error (the face's offset from the
optical axis, and its horizontal and vertical parts), and the face's yaw seen from the camera with
the camera's angle from square on (truth), each axis scaled to the hold (the flight to the teacher
runs off it); the call's phases (fly, find, approach, hold, lost, search) shade the time axis. `teacher_rows` gives the summary table's rows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .teacher_record import CENTRED_M, SQUARE_DEG, STANDOFF_TOL_M

__all__ = ["plot_teacher_call", "teacher_rows"]

_PHASE_COLOURS = {"fly": "#f2f2f2", "find": "#fff2cc", "approach": "#e2efda", "hold": "#ddebf7",
                  "lost": "#fce4d6", "search": "#f8cbad"}


def _phase_bands(ax: Any, t: np.ndarray, phase: np.ndarray) -> None:
    if not len(t):
        return
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phase[i] != phase[start]:
            ax.axvspan(t[start], t[i - 1], color=_PHASE_COLOURS.get(str(phase[start]), "#ffffff"), zorder=0)
            ax.text(0.5 * (t[start] + t[i - 1]), 1.0, str(phase[start]), transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=6, clip_on=True)
            start = i


def plot_teacher_call(record: str | Path, out: str | Path) -> Path | None:
    """Write ``teacher.png`` into ``out`` from ``record`` (None: the record has no call rows)."""
    record, out = Path(record), Path(out)
    path = record / "teacher.npz"
    if not path.exists():
        return None
    d = dict(np.load(path))
    if not len(d.get("t", ())):
        return None
    meta = json.loads((record / "teacher.json").read_text(encoding="utf-8")) if (record / "teacher.json").exists() else {}
    standoff = float(meta["calls"][0]["standoff_m"]) if meta.get("calls") else math.nan
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, phase = d["t"], d["phase"]
    truth = "true_distance" in d
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    ax = axes[0]
    _phase_bands(ax, t, phase)
    if math.isfinite(standoff):
        ax.axhspan(standoff - STANDOFF_TOL_M, standoff + STANDOFF_TOL_M, color="#2ca02c", alpha=0.12, zorder=1,
                   label=f"stand-off ± {100 * STANDOFF_TOL_M:.0f} cm")
        ax.axhline(standoff, color="#2ca02c", lw=0.8, zorder=1)
    ax.plot(t, d["est_distance"], ".", ms=2, color="#9467bd", label="face pose (estimate)", zorder=3)
    if truth:
        ax.plot(t, d["true_distance"], color="k", lw=0.9, label="truth", zorder=2)
    if math.isfinite(standoff):
        ax.set_ylim(standoff - 0.5, standoff + 0.8)
    ax.set_ylabel("camera to face (m)")
    ax.legend(loc="upper right", fontsize=7)
    ax = axes[1]
    _phase_bands(ax, t, phase)
    ax.axhline(100 * CENTRED_M, color="#d62728", lw=0.8, ls="--", label=f"{100 * CENTRED_M:.0f} cm")
    ax.plot(t, 100 * d["est_offset"], ".", ms=2, color="#9467bd", label="offset (estimate)", zorder=3)
    if truth:
        ax.plot(t, 100 * d["true_offset"], color="k", lw=0.9, label="offset (truth)", zorder=2)
        ax.plot(t, 100 * d["true_face_x"], color="#1f77b4", lw=0.6, label="horizontal (truth, + right)", zorder=2)
        ax.plot(t, 100 * d["true_face_y"], color="#ff7f0e", lw=0.6, label="vertical (truth, + down)", zorder=2)
    ax.set_ylim(-15.0, 30.0)
    ax.set_ylabel("face off the optical axis (cm)")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax = axes[2]
    _phase_bands(ax, t, phase)
    ax.axhline(SQUARE_DEG, color="#d62728", lw=0.8, ls="--", label=f"square within {SQUARE_DEG:.0f} deg")
    ax.plot(t, d["est_face_yaw_deg"], ".", ms=2, color="#9467bd", label="face yaw (estimate)", zorder=3)
    if truth:
        ax.plot(t, d["true_face_yaw_deg"], color="k", lw=0.9, label="face yaw (truth)", zorder=2)
        ax.plot(t, d["true_square_deg"], color="#8c564b", lw=0.7, label="camera from square (truth)", zorder=2)
    ax.set_ylim(-45.0, 45.0)
    ax.set_ylabel("deg")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.suptitle("Teacher call: face servo (thesis §4.7.2, Fig. 4.21)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    target = out / "teacher.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def teacher_rows(record: str | Path) -> list[tuple[str, str]]:
    """Summary-table rows of the record's calls and interventions (empty without ``teacher.json``)."""
    path = Path(record) / "teacher.json"
    if not path.exists():
        return []
    meta = json.loads(path.read_text(encoding="utf-8"))
    rows = [(f"intervention at {x['t']:.1f} s", f"{x['kind']} ({x['reason']})") for x in meta.get("interventions", [])]
    for k, c in enumerate(meta.get("calls", []), 1):
        rows.append((f"teacher call {k}", f"{c['source']}, {c['pre_empted']} pre-empted, {c['reason']}; "
                                          f"held {c['hold_s']:.1f} s at {c['standoff_m']:.2f} m"))
        if "ok_fraction" in c:
            rows.append((f"teacher call {k}: in view (±{100 * STANDOFF_TOL_M:.0f} cm, {100 * CENTRED_M:.0f} cm, "
                         f"{SQUARE_DEG:.0f} deg)", f"{100 * c['ok_fraction']:.0f} % of the hold"))
            rows.append((f"teacher call {k}: median errors", f"stand-off {100 * c['median_distance_error_m']:.1f} cm, "
                                                            f"centring {100 * c['median_offset_m']:.1f} cm, "
                                                            f"square {c['median_square_deg']:.1f} deg"))
        if "min_distance_m" in c:
            rows.append((f"teacher call {k}: closest to the face", f"{c['min_distance_m']:.2f} m"))
    return rows
