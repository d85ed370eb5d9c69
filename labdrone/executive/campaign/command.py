"""``labdrone campaign``: fly the mission (or an experiment) on many simulator seeds.

Each seed is one simulated flight (`labdrone.executive.campaign.tasks.MissionTask`, or an
experiment's ``run_seed`` with ``--experiment``); the seeds run in ``--jobs`` worker processes, or
as Ray tasks with ``--ray [ADDRESS]`` (no address: a Ray started on this machine with ``--jobs``
CPUs). Prints per seed the figures and the verdict by the thesis' criteria (tree completed,
landed within 10 cm of the pad centre, held centred — within 5 cm in 3-D and 5 deg of the
stand-off view, ground truth — for >= 90 % of the inspection) and the success count; a progress
bar on stderr; ``--json FILE`` writes one JSON object (the figures and ``per_seed``), ``--csv
FILE`` one row per seed (``-`` for standard output).

``--set KEY=VALUE`` overrides a lab-description key by its dotted path (``mission.inspect_s=30``,
``sim.video.delay_s=0.12``, ``instruments[0].width_m=0.3``), validated by the lab's reader.

Exit status: 0 every seed succeeded, 1 some failed, 2 bad input (seeds, tree, lab, an override,
an unknown experiment, an unreachable Ray address, ``--jobs`` < 1).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from typing import Any

from . import CampaignError, parse_seed_list, run_seeds
from .tasks import TREES, ExperimentTask, MissionTask, campaign_figures

__all__ = ["add_arguments", "build_task", "format_table", "json_ready", "run", "write_csv"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument("--seeds", type=int, default=10, metavar="N", help="fly seeds FIRST..FIRST+N-1 (default 10)")
    seeds.add_argument("--seed-list", metavar="LIST", help="the seeds to fly, e.g. 3,7,200-219")
    parser.add_argument("--first", type=int, default=0, metavar="S", help="first seed with --seeds (default 0)")
    parser.add_argument("--tree", default=str(TREES / "inspect_instrument.xml"), metavar="FILE",
                        help="mission tree (default: the shipped inspect_instrument.xml)")
    parser.add_argument("--lab", metavar="TOML", help="lab description (default: the shipped trees/lab.toml)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                        help="override a lab-description key by dotted path (repeatable), e.g. mission.inspect_s=30")
    parser.add_argument("--inspect-s", type=float, metavar="T", help="inspection time (s; default the lab's)")
    parser.add_argument("--experiment", metavar="NAME",
                        help="run this experiment's per-seed task instead of the mission (see labdrone experiment)")
    parser.add_argument("--out", metavar="DIR", help="with --experiment: the experiment's output directory")
    parser.add_argument("--jobs", type=int, default=1, metavar="J", help="worker processes (default 1)")
    parser.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                        help="run the seeds on Ray: no ADDRESS starts one on this machine (--jobs CPUs); "
                             "'auto', HOST:PORT or ray://HOST:PORT joins a cluster")
    parser.add_argument("--json", metavar="FILE",
                        help="write the figures and per-seed rows as one JSON object (-: standard output)")
    parser.add_argument("--csv", metavar="FILE", help="write one CSV row per seed (-: standard output)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")


def _fail(message: str) -> int:
    print(f"labdrone campaign: {message}", file=sys.stderr)
    return 2


def _seeds(args: argparse.Namespace) -> list[int]:
    if args.seed_list is not None:
        return parse_seed_list(args.seed_list)
    if args.seeds < 1 or args.first < 0:
        raise CampaignError(f"--seeds must be >= 1 and --first >= 0; got --seeds {args.seeds} --first {args.first}")
    return list(range(args.first, args.first + args.seeds))


def _overrides(items: Sequence[str]) -> dict[str, Any]:
    from labdrone.lab.overrides import parse_override

    return dict(parse_override(item) for item in items)


def build_task(args: argparse.Namespace, workdir: str) -> Any:
    """The per-seed task the options ask for (raises `CampaignError` / `LabConfigError` on bad
    input); a lab variant for ``--set`` is written into ``workdir``."""
    from labdrone.lab import LabConfigError, default_lab_path, load_lab
    from labdrone.lab.overrides import lab_with_overrides

    if args.experiment is not None:
        try:
            from labdrone.executive.experiments import EXPERIMENTS
        except ImportError as exc:
            raise CampaignError(f"--experiment: the experiments are not available ({exc})") from None
        if args.experiment not in EXPERIMENTS:
            raise CampaignError(f"--experiment: unknown experiment {args.experiment!r}; "
                                f"known: {', '.join(sorted(EXPERIMENTS))}")
        _overrides(args.overrides)  # the syntax checked here; the experiment applies them to its lab
        overrides = {k: v for k, _, v in (o.partition("=") for o in args.overrides)}
        return ExperimentTask(args.experiment, None if args.out is None else os.path.abspath(args.out), overrides)
    if not os.path.isfile(args.tree):
        raise CampaignError(f"--tree: no such tree file: {args.tree}")
    if args.inspect_s is not None and not (math.isfinite(args.inspect_s) and args.inspect_s > 0):
        raise CampaignError(f"--inspect-s: expected a time > 0 s; got {args.inspect_s}")
    source = os.path.abspath(args.lab) if args.lab is not None else str(default_lab_path())
    try:
        lab = str(lab_with_overrides(source, _overrides(args.overrides), workdir))
        load_lab(lab)
    except LabConfigError as exc:
        raise CampaignError(f"{'--set' if args.overrides else '--lab'}: {exc}") from None
    return MissionTask(tree=os.path.abspath(args.tree), lab=lab, inspect_s=args.inspect_s)


def run(args: argparse.Namespace) -> int:
    if args.jobs < 1:
        return _fail(f"--jobs must be >= 1; got {args.jobs}")
    if args.out is not None and args.experiment is None:
        return _fail("--out goes with --experiment (the mission's rows are the output)")
    from labdrone.lab import LabConfigError

    with tempfile.TemporaryDirectory(prefix="labdrone-campaign-") as workdir:
        try:
            seeds = _seeds(args)
            task = build_task(args, workdir)
            if args.ray is not None:
                _check_ray(args.ray)
            rows = run_seeds(task, seeds, jobs=args.jobs, ray_address=args.ray,
                             progress=None if args.quiet else sys.stderr)
        except (CampaignError, LabConfigError) as exc:
            return _fail(str(exc))
    figures = campaign_figures(rows)
    if args.json is not None:
        _write(args.json, json.dumps(json_ready({**figures, "per_seed": rows}), default=str, allow_nan=False) + "\n")
    if args.csv is not None:
        buf = io.StringIO()
        write_csv(buf, rows)
        _write(args.csv, buf.getvalue())
    if not args.quiet and "-" not in (args.json, args.csv):
        print(format_table(rows, figures))
    return 0 if figures["successes"] == len(rows) else 1


def _check_ray(address: str) -> None:
    """Ray installed and, for HOST:PORT, reachable — before any seed is queued (fails in seconds)."""
    from . import _check_reachable, _ray_module

    _ray_module()
    if address not in ("local", "auto"):
        _check_reachable(address)


def json_ready(v: Any) -> Any:
    """A row value for JSON: NaN/inf -> None (strict JSON), numpy scalars -> Python."""
    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _write(path: str, text: str) -> None:
    if path == "-":
        sys.stdout.write(text)
        return
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(text)


def write_csv(stream: Any, rows: Sequence[Mapping[str, Any]]) -> None:
    """One CSV row per seed; the columns are every key of the rows, in first-seen order."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(stream, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: json.dumps(json_ready(v)) if isinstance(v, (dict, list)) else v for k, v in r.items()})


def _cm(v: Any) -> str:
    return f"{100 * v:.1f}" if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else "-"


def format_table(rows: Sequence[Mapping[str, Any]], figures: Mapping[str, Any]) -> str:
    """The per-seed table and the summary line the terminal shows."""
    lines = []
    mission = any("centred_fraction" in r for r in rows)
    if mission:
        lines.append(f"{'seed':>5} {'ok':>3} {'landing cm':>10} {'centred %':>9} {'lat cm':>6} {'3-D cm':>6} "
                     f"{'max 3-D':>7} {'depth cm':>8} {'deg':>4} {'losses':>6} {'sim s':>6} {'wall s':>6}  why")
    for r in rows:
        ok = "yes" if r.get("success") else "NO"
        why = r.get("why") or r.get("error") or ""
        if mission and "centred_fraction" in r:
            cf = r["centred_fraction"]
            deg = r["median_centre_error_deg"]
            lines.append(
                f"{r['seed']:5d} {ok:>3} {_cm(r['landing_error_m']):>10} "
                f"{'-' if not math.isfinite(cf) else f'{100 * cf:.0f}':>9} {_cm(r['median_centre_error_m']):>6} "
                f"{_cm(r['median_error_3d_m']):>6} {_cm(r['max_error_3d_m']):>7} "
                f"{_cm(r['median_standoff_error_m']):>8} "
                f"{'-' if not math.isfinite(deg) else f'{deg:.1f}':>4} {r['tracking_losses']:6d} "
                f"{r['duration_s']:6.1f} {r['wall_s']:6.1f}  {why}")
        else:
            figs = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()
                             if k not in ("seed", "success", "why", "error") and not isinstance(v, (dict, list)))
            lines.append(f"{r['seed']:5d} {ok:>3}  {figs}" + (f"  ({why})" if why else ""))
    summary = f"successes: {figures['successes']}/{figures['seeds']}"
    if mission:
        summary += (f" (thesis criteria: completed, landed <= 10 cm, held centred 5 cm 3-D / 5 deg >= 90 %); "
                    f"median landing error {_cm(figures.get('median_landing_error_m'))} cm, median centred "
                    f"{_cm(figures.get('median_centred_fraction'))} %, median 3-D error "
                    f"{_cm(figures.get('median_median_error_3d_m'))} cm")
    if figures["failed"]:
        summary += "\nfailed: " + "; ".join(f"seed {s}: {why}" for s, why in figures["failed"].items())
    return "\n".join(lines + [summary])
