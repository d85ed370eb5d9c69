"""``labdrone report RECORD``: plots and a summary table of a flight record directory.

Reads what ``labdrone run --record RECORD`` wrote (``mission.npz``, ``mission.json``, and
``truth.npz`` when the flight was simulated) and writes, next to them (or into ``--out``):

- ``pose.png``: x, y, z and yaw against time, estimate coloured by the localisation source that
  corrected it, the ground truth and the autopilot's target, stage bands (thesis Figs. 3.28/3.29),
  the kick instants (simulated kicks and pushes: thesis Figs. 3.12-3.26), and a shadow estimate
  when the record has ``shadow.npz`` (``labdrone experiment z-kick`` / ``slam-vs-homography``);
- ``path.png``: the XY path seen from above, estimate and truth, landmarks and the pad, the shadow
  estimate if any (Figs. 3.31-3.32);
- ``commands.png``: the four normalised control commands with the stage bands;
- ``tracking.png``: tracker status and score, the source in charge (hand-overs), the kick instants;
- ``teacher.png``: a teacher call's face servo, distance, centring and face yaw against time
  (`labdrone.executive.teacher_report`; when the record has a call);
- ``summary.md``: the mission summary as a table (also printed).

``--web [HOST:]PORT`` instead serves the mission's web page replaying the record (video, stages,
tree; `labdrone.executive.web.replay`) until Ctrl-C, on loopback.

Matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["add_arguments", "run", "make_report"]

_SOURCE_COLOURS = {"none": "#999999", "world": "#1f77b4", "object": "#d62728", "pad": "#2ca02c", "face": "#9467bd"}
_STAGE_COLOURS = ("#f7f7f7", "#e8eef7")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone report``."""
    parser.add_argument("record", help="flight record directory (labdrone run --record DIR)")
    parser.add_argument("--out", metavar="DIR", help="where the PNGs go (default: the record directory)")
    parser.add_argument("--web", metavar="[HOST:]PORT",
                        help="serve the web page replaying the record (camera, stages, tree) on loopback PORT "
                             "instead of writing the plots; Ctrl-C stops it")


def _stage_bands(ax: Any, stage_log: list, t_end: float) -> None:
    spans = list(stage_log) + [[t_end, ""]]
    for k, ((t0, name), (t1, _)) in enumerate(zip(spans, spans[1:])):
        if name == "IDLE":
            continue
        ax.axvspan(t0, t1, color=_STAGE_COLOURS[k % 2], zorder=0)
        ax.text(0.5 * (t0 + t1), 1.0, name, transform=ax.get_xaxis_transform(), ha="center", va="bottom",
                fontsize=6, rotation=0, clip_on=True)


def _scatter_by_source(ax: Any, t: np.ndarray, v: np.ndarray, source: np.ndarray) -> None:
    for name in np.unique(source):
        sel = source == name
        ax.scatter(t[sel], v[sel], s=2, color=_SOURCE_COLOURS.get(str(name), "#ff7f0e"), label=f"estimate ({name})",
                   zorder=3)


def _kick_lines(ax: Any, truth: dict | None) -> None:
    """Dotted vertical lines at the simulated kicks (truth events "kick")."""
    if truth is None or "event_t" not in truth:
        return
    for t, kind in zip(truth["event_t"], truth["event_kind"]):
        if str(kind) == "kick":
            ax.axvline(float(t), color="#8c564b", ls=":", lw=1.0, zorder=1, label="kick")


def _load_shadow(record: Path) -> dict | None:
    path = record / "shadow.npz"
    return dict(np.load(path)) if path.exists() else None


def _truth_at(truth: dict, t: np.ndarray) -> np.ndarray | None:
    if truth is None:
        return None
    tt, st = truth["t"], truth["state"]
    out = np.empty((len(t), st.shape[1]))
    for j in range(st.shape[1]):
        out[:, j] = np.interp(t, tt, st[:, j])
    return out


def summary_table(summary: dict) -> str:
    """The summary as a Markdown table."""
    def pct(v: float) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.0f} %"

    def cm(v: float) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f} cm"

    rows = [("outcome", summary["outcome"]), ("reason", summary["reason"]),
            ("duration", f"{summary['duration_s']:.1f} s")]
    rows += [(f"stage {name}", f"{d:.1f} s") for name, d in summary["stages"]]
    rows += [("inspection", f"{summary['inspection_s']:.1f} s"),
             ("held centred (5 cm, 5 deg)", f"{pct(summary['centred_fraction'])} of the inspection"),
             ("median centring error", cm(summary["median_centre_error_m"])),
             ("median stand-off error", cm(summary.get("median_standoff_error_m", math.nan))),
             ("tracking losses", str(summary["tracking_losses"])),
             ("source hand-overs", str(summary["source_switches"])),
             ("landed", "-" if summary["landed"] is None else ("yes" if summary["landed"] else "NO")),
             ("landing error from the pad centre", cm(summary["landing_error_m"])),
             ("battery at the end", pct(summary["battery_end"]))]
    lines = ["| figure | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines)


def make_report(record: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write the report files of ``record`` into ``out`` (default ``record``); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    record = Path(record)
    out = Path(out) if out is not None else record
    out.mkdir(parents=True, exist_ok=True)
    m = np.load(record / "mission.npz")
    meta = json.loads((record / "mission.json").read_text(encoding="utf-8"))
    truth = dict(np.load(record / "truth.npz")) if (record / "truth.npz").exists() else None
    t = m["t"]
    t_end = float(t[-1]) if len(t) else 0.0
    source = m["source"]
    stage_log = meta["stage_log"]
    true_x = _truth_at(truth, t)
    shadow = _load_shadow(record)
    written = []

    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    for ax, (col, tgt, j, unit, scale) in zip(axes, (("x", "tgt_x", 0, "m", 1.0), ("y", "tgt_y", 1, "m", 1.0),
                                                      ("z", "tgt_z", 2, "m", 1.0),
                                                      ("yaw", "tgt_yaw", 8, "deg", math.degrees(1.0)))):
        _stage_bands(ax, stage_log, t_end)
        if true_x is not None:
            ax.plot(t, true_x[:, j] * scale, color="k", lw=0.8, label="truth", zorder=2)
        ax.plot(t, m[tgt] * scale, color="#ff7f0e", lw=1.0, ls="--", label="target", zorder=2)
        _scatter_by_source(ax, t, m[col] * scale, source)
        if shadow is not None:
            ax.plot(shadow["t"], shadow[col] * scale, color="#e377c2", lw=0.9, ls="-.", zorder=2,
                    label=str(shadow["label"]))
        _kick_lines(ax, truth)
        ax.set_ylabel(f"{col} ({unit})")
    handles, labels = axes[0].get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    axes[0].legend(unique.values(), unique.keys(), loc="upper left", fontsize=7, markerscale=4, ncol=4)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Pose per axis: estimate by localisation source, truth, target")
    fig.tight_layout()
    written.append(out / "pose.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 7))
    if true_x is not None:
        ax.plot(true_x[:, 0], true_x[:, 1], color="k", lw=0.8, label="truth")
    for name in np.unique(source):
        sel = source == name
        ax.scatter(m["x"][sel], m["y"][sel], s=2, color=_SOURCE_COLOURS.get(str(name), "#ff7f0e"),
                   label=f"estimate ({name})")
    if shadow is not None:
        ax.plot(shadow["x"], shadow["y"], color="#e377c2", lw=0.9, ls="-.", label=str(shadow["label"]))
    for name, T in meta["landmarks"].items():
        T = np.asarray(T)
        ax.plot(T[0][3], T[1][3], marker="s" if name == "pad" else "^", ms=8, ls="", label=f"landmark {name}")
        normal = -T[0][2], -T[1][2]  # the panel's outward normal (frame z points into the plane)
        if name != "pad":
            ax.arrow(T[0][3], T[1][3], 0.5 * normal[0], 0.5 * normal[1], width=0.01, color="#444444")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="best")
    ax.set_title("XY path seen from above")
    fig.tight_layout()
    written.append(out / "path.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(4, 1, figsize=(11, 8), sharex=True)
    for ax, col in zip(axes, ("cmd_roll", "cmd_pitch", "cmd_gaz", "cmd_yaw")):
        _stage_bands(ax, stage_log, t_end)
        ax.plot(t, m[col], lw=0.8)
        ax.set_ylabel(col[4:])
        ax.set_ylim(-1.05, 1.05)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Control commands (normalised; hover = 0)")
    fig.tight_layout()
    written.append(out / "commands.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(11, 5), sharex=True)
    levels = {"off": 0, "lost": 1, "detected": 2, "tracked": 3}
    track = np.array([levels.get(str(s), 0) for s in m["track"]])
    _stage_bands(axes[0], stage_log, t_end)
    axes[0].step(t, track, where="post", lw=0.8)
    axes[0].set_yticks(list(levels.values()), list(levels))
    axes[0].set_ylabel("tracker")
    _kick_lines(axes[0], truth)
    _stage_bands(axes[1], stage_log, t_end)
    src_names = sorted(set(str(s) for s in m["switch"]) | set(str(s) for s in source))
    axes[1].step(t, [src_names.index(str(s)) for s in m["switch"]], where="post", lw=1.2, label="source in charge")
    axes[1].step(t, [src_names.index(str(s)) for s in source], where="post", lw=0.6, ls=":", label="last correction")
    axes[1].set_yticks(range(len(src_names)), src_names)
    axes[1].legend(fontsize=7)
    axes[1].set_xlabel("time (s)")
    fig.suptitle("Tracking status and localisation source")
    fig.tight_layout()
    written.append(out / "tracking.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    from .teacher_report import plot_teacher_call, teacher_rows

    teacher_png = plot_teacher_call(record, out)
    if teacher_png is not None:
        written.append(teacher_png)
    table = summary_table(meta["summary"])
    extra = teacher_rows(record)
    if extra:
        table += "\n" + "\n".join(f"| {a} | {b} |" for a, b in extra)
    written.append(out / "summary.md")
    written[-1].write_text("# Mission summary\n\n" + table + "\n", encoding="utf-8")
    return written


def run(args: argparse.Namespace) -> int:
    """Write the report; exit 0, or 2 when the record is missing or unreadable."""
    record = Path(args.record)
    if getattr(args, "web", None):
        from .web.replay import RecordError, serve_record

        try:
            serve_record(record, args.web)
        except (RecordError, ValueError, OSError) as exc:
            print(f"labdrone report: {exc}", file=sys.stderr)
            return 2
        return 0
    if not (record / "mission.npz").exists() or not (record / "mission.json").exists():
        print(f"labdrone report: {record} is not a mission flight record (no mission.npz / mission.json; "
              "write one with labdrone run TREE --record DIR)", file=sys.stderr)
        return 2
    try:
        paths = make_report(record, args.out)
    except (OSError, ValueError, KeyError) as exc:
        print(f"labdrone report: cannot read {record}: {exc}", file=sys.stderr)
        return 2
    meta = json.loads((record / "mission.json").read_text(encoding="utf-8"))
    print(summary_table(meta["summary"]))
    for p in paths:
        print(f"wrote {p}")
    return 0
