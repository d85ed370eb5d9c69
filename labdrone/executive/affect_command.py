"""``labdrone affect SOURCE``: the student's state from a webcam video, a webcam or a synthetic student.

Every frame goes through the face pipeline and the affect estimator
(`labdrone.executive.student.StudentStateEstimator`). Written:

- ``--out FILE`` (``.csv`` or ``.jsonl``): per frame the landmarks, the head pose, the cues, every
  evidence's masses, the fused mass, the conflict and the decision (and the synthetic student's
  truth when the source is a script);
- ``--plot DIR``: thesis Figs. 4.15-4.20 — the yaw, pitch and head-speed signals (raw and window
  mean) with their mass functions, the smile and AU4 detections with theirs, the fused masses and
  the decisions over time (``fig_4_15_yaw.png`` ... ``fig_4_20_fusion.png``);
- ``--video FILE``: the frames annotated with the landmarks, the head pose's axes and the state.

Without ``--out`` a short summary is printed (the decision timeline). A progress line goes to
stderr for files and scripts. Exit 0, or 2 with a message for an unreadable source or a bad lab.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = ["add_arguments", "run", "decision_timeline"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone affect``."""
    parser.add_argument("source", nargs="?", help="a video file, or a synthetic-student script (.toml, "
                                                  "e.g. trees/students/thesis_4_6_2.toml)")
    parser.add_argument("--camera", type=int, metavar="N", help="read webcam N instead of a file")
    parser.add_argument("--lab", metavar="TOML", help="lab description ([student] webcam, [affect]; "
                                                      "default: the shipped trees/lab.toml)")
    parser.add_argument("--out", metavar="FILE", help="per-frame results, .csv or .jsonl")
    parser.add_argument("--plot", metavar="DIR", help="write thesis Figs. 4.15-4.20 as PNGs into DIR")
    parser.add_argument("--video", metavar="FILE", help="write the annotated frames as a video (.mp4, .mkv)")
    parser.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def _open(args: argparse.Namespace, lab: Any) -> Any:
    from labdrone.executive.clock import WallClock
    from labdrone.executive.student import open_student_source

    if (args.source is None) == (args.camera is None):
        raise ValueError("give a SOURCE (video file or .toml script) or --camera N, not both")
    spec = f"camera:{args.camera}" if args.camera is not None else args.source
    cam = lab.student.webcam
    return open_student_source(spec, clock=WallClock(), width=cam.width, height=cam.height)


def _row(step: Any) -> dict[str, Any]:
    """One flat record of a `StudentStep` (JSON-ready; nan as null)."""
    from labdrone.estimation.affect_models import AFFECT_FRAME

    c, r = step.cues, step.result
    p = c.pose
    row: dict[str, Any] = {
        "t": step.t, "face": bool(c.face_found), "search": c.search.value if hasattr(c.search, "value") else str(c.search),
        "yaw": None if p is None else p.yaw, "pitch": None if p is None else p.pitch,
        "roll": None if p is None else p.roll,
        "tx": None if p is None else float(p.translation[0]), "ty": None if p is None else float(p.translation[1]),
        "tz": None if p is None else float(p.translation[2]),
        "reproj_px": None if p is None else p.reprojection_rms_px,
        "au4": bool(c.au4), "au4_score": c.au4_score, "smile": bool(c.smile), "smile_score": c.smile_score,
        "v_t": c.translation_speed, "v_r": c.rotation_speed,
        "yaw_mean": r.yaw_mean, "pitch_mean": r.pitch_mean, "v_t_mean": r.translation_speed_mean,
        "v_r_mean": r.rotation_speed_mean, "conflict": r.conflict, "decision": r.decision or "",
    }
    for name, m in r.evidence.items():
        for mask, mass in m.focal_sets():
            row[f"m_{name}[{AFFECT_FRAME.label(mask)}]"] = mass
    for mask, mass in r.fused.focal_sets():
        row[f"m_fused[{AFFECT_FRAME.label(mask)}]"] = mass
    for state, v in step.pignistic.items():
        row[f"betp_{state}"] = v
    if c.landmarks is not None:
        row["landmarks"] = [round(float(v), 2) for v in np.asarray(c.landmarks).ravel()]
    if step.truth is not None:
        tr = step.truth
        row.update({"truth_yaw": tr.yaw, "truth_pitch": tr.pitch, "truth_roll": tr.roll,
                    "truth_au4": tr.au4, "truth_smile": tr.smile})
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def decision_timeline(times: list[float], decisions: list[str]) -> list[tuple[float, float, str]]:
    """Runs of equal decisions as (start s, end s, decision or "none")."""
    runs: list[tuple[float, float, str]] = []
    for t, d in zip(times, decisions):
        d = d or "none"
        if runs and runs[-1][2] == d:
            runs[-1] = (runs[-1][0], t, d)
        else:
            runs.append((t, t, d))
    return runs


class _Writer:
    """Per-frame rows to CSV (columns from the first rows; landmarks as one field) or JSON lines."""

    def __init__(self, path: Path) -> None:
        if path.suffix not in (".csv", ".jsonl"):
            raise ValueError(f"--out {path}: expected a .csv or .jsonl file")
        self.path = path
        self._f: TextIO = path.open("w", encoding="utf-8", newline="")
        self._csv: csv.DictWriter | None = None
        self._rows: list[dict[str, Any]] = []

    def write(self, row: dict[str, Any]) -> None:
        if self.path.suffix == ".jsonl":
            self._f.write(json.dumps(row, ensure_ascii=False) + "\n")
        else:
            self._rows.append(row)  # CSV columns are the union of every row's keys: written at close

    def close(self) -> None:
        if self.path.suffix == ".csv":
            keys: dict[str, None] = {}
            for row in self._rows:
                keys.update(dict.fromkeys(row))
            w = csv.DictWriter(self._f, fieldnames=list(keys), restval="")
            w.writeheader()
            for row in self._rows:
                w.writerow({k: (" ".join(map(str, v)) if isinstance(v, list) else v) for k, v in row.items()})
        self._f.close()


def run(args: argparse.Namespace) -> int:
    """Analyse the source; exit 0, or 2 for an unreadable source or options."""
    from labdrone.config_reader import LabConfigError
    from labdrone.executive.student import StudentSourceError, StudentStateEstimator
    from labdrone.lab import default_lab_path, load_lab

    try:
        lab = load_lab(args.lab or default_lab_path())
    except LabConfigError as exc:
        print(f"labdrone affect: {exc}", file=sys.stderr)
        return 2
    try:
        source = _open(args, lab)
        writer = _Writer(Path(args.out)) if args.out else None
    except (StudentSourceError, ValueError, OSError) as exc:
        print(f"labdrone affect: {exc}", file=sys.stderr)
        return 2
    estimator = StudentStateEstimator(lab)
    annotator = None
    if args.video:
        from labdrone.executive.student_plots import VideoAnnotator

        try:
            annotator = VideoAnnotator(args.video, estimator.pipeline.camera, fps=lab.student.webcam.rate_hz)
        except ValueError as exc:
            print(f"labdrone affect: {exc}", file=sys.stderr)
            source.close()
            return 2
    rows: list[dict[str, Any]] = []
    total = source.frame_count
    n = 0
    try:
        for frame in source:
            step = estimator.step(frame)
            row = _row(step)
            rows.append(row)
            if writer is not None:
                writer.write(row)
            if annotator is not None:
                annotator.add(frame.image, step)
            n += 1
            if not args.quiet and total and (n % 15 == 0 or n == total):
                print(f"\r{n}/{total} frames ({100 * n / total:3.0f} %)", end="", file=sys.stderr, flush=True)
            if args.max_frames is not None and n >= args.max_frames:
                break
    except KeyboardInterrupt:
        print("\nlabdrone affect: interrupted", file=sys.stderr)
    finally:
        source.close()
        if writer is not None:
            writer.close()
        if annotator is not None:
            annotator.close()
    if not args.quiet and total:
        print(file=sys.stderr)
    problem = getattr(source, "decode_error", "")
    if problem:
        print(f"warning: {problem}", file=sys.stderr)
    if n == 0:
        print(f"labdrone affect: {source.name}: no frame could be read", file=sys.stderr)
        return 2
    if args.plot:
        from labdrone.executive.student_plots import plot_affect

        written = plot_affect(rows, Path(args.plot))
        print(f"wrote {len(written)} plots to {args.plot}")
    faces = sum(1 for r in rows if r["face"])
    print(f"{source.name}: {n} frames, face in {faces} ({100 * faces / n:.0f} %)")
    for start, end, decision in decision_timeline([r["t"] for r in rows], [r["decision"] for r in rows]):
        if end - start >= 1.0 or decision != "none":
            print(f"  {start:7.1f} - {end:7.1f} s  {decision}")
    return 0
