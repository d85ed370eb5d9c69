"""``labdrone experiment NAME``: fly one of the thesis' experiments and print its table.

::

    labdrone experiment NAME [--seed S] [--seeds N] [--out DIR] [--json] [--set KEY=VALUE ...]
                             [--jobs J] [--ray ADDRESS]

NAME is one of `EXPERIMENTS` (``kicks``, ``z-kick``, ``moving-instrument``, ``full``,
``slam-vs-homography``). ``--seeds N`` flies the seeds S .. S+N-1 (S: ``--seed``, default the scenario's
``experiment.seed``, the seed its sizes were tuned on)
through `labdrone.executive.campaign.run_seeds` (``--jobs`` worker processes, or a Ray cluster
with ``--ray``). ``--out DIR`` keeps, per seed, the flight record in ``DIR/seed_S/`` with its
plots (`labdrone.executive.report_command.make_report`: pose per axis with the localisation
source, the kick instants and the shadow estimate, tracking status, path) and ``row.json``, and
writes ``DIR/table.md`` and ``DIR/table.json``. ``--set`` changes a scenario key
(`labdrone.executive.experiments.scenario`). The table (Markdown, or JSON with ``--json``) goes
to stdout. Exit status: 0 when every seed succeeded, 1 when one did not, 2 for bad input.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from . import EXPERIMENTS, Experiment
from .scenario import ExperimentError, load_scenario, markdown_table

__all__ = ["add_arguments", "run", "seed_task", "format_table"]

DEFAULT_SEED = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone experiment``."""
    parser.add_argument("name", metavar="NAME", help="experiment: " + ", ".join(EXPERIMENTS))
    parser.add_argument("--seed", type=int, default=None,
                        help="first seed (default: the scenario's experiment.seed, the one it was tuned on)")
    parser.add_argument("--seeds", type=int, default=1, metavar="N", help="fly N seeds from --seed on (default 1)")
    parser.add_argument("--out", metavar="DIR", help="keep the flight records, plots and tables here")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="change a scenario key: experiment.KEY=VALUE or [lab.]SECTION.KEY=VALUE (repeatable)")
    parser.add_argument("--jobs", type=int, default=1, metavar="J", help="worker processes for --seeds (default 1)")
    parser.add_argument("--ray", metavar="ADDRESS", help="run the seeds on a Ray cluster (local, auto, HOST:PORT)")


def seed_task(name: str, out: str | None, overrides: Mapping[str, str], seed: int) -> dict[str, Any]:
    """Fly experiment ``name`` with ``seed`` (a picklable task for `run_seeds` once the first three
    arguments are bound); with ``out`` the record, its plots and ``row.json`` go to ``out/seed_S``."""
    experiment = EXPERIMENTS[name]
    record = None if out is None else str(Path(out) / f"seed_{seed}")
    row = experiment.run_seed(seed, record, dict(overrides))
    if record is not None:
        from labdrone.executive.report_command import make_report

        if (Path(record) / "mission.npz").exists():
            make_report(record)
        (Path(record) / "row.json").write_text(json.dumps(row, indent=1) + "\n", encoding="utf-8")
    return row


def _cell(row: Mapping[str, Any], key: str) -> Any:
    v = row.get(key)
    return v if not isinstance(v, (list, dict)) else json.dumps(v)


def format_table(experiment: Experiment, rows: list[dict[str, Any]]) -> str:
    """The Markdown report: the thesis' result, one line per seed, and the per-item details."""
    head = ["seed", "success"] + list(experiment.figures) + ["why not"]
    lines = [f"# labdrone experiment {experiment.name}", "", experiment.description, "",
             f"Thesis: {experiment.thesis_result}.", "",
             markdown_table(head, [[r.get("seed"), bool(r.get("success"))] + [_cell(r, k) for k in experiment.figures]
                                   + [r.get("why") or r.get("error") or ""] for r in rows])]
    for r in rows:
        for key, value in r.items():
            if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
                cols = list(value[0])
                lines += ["", f"Seed {r['seed']}, {key}:", "", markdown_table(cols, [[v.get(c) for c in cols]
                                                                                     for v in value])]
        rest = {k: v for k, v in r.items() if k not in ("seed", "success", "why", "error") and k not in
                experiment.figures and not isinstance(v, list)}
        if rest:
            lines += ["", f"Seed {r['seed']}, all figures:", "",
                      markdown_table(["figure", "value"], [[k, _cell(rest, k)] for k in rest])]
    ok = sum(bool(r.get("success")) for r in rows)
    lines += ["", f"{ok}/{len(rows)} seeds succeeded."]
    return "\n".join(lines) + "\n"


def _overrides(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ExperimentError(f"--set {pair!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def run(args: argparse.Namespace) -> int:
    """Fly the experiment's seeds; print the table. Exit 0 / 1 (a seed failed) / 2 (bad input)."""
    def bad(message: str) -> int:
        print(f"labdrone experiment: {message}", file=sys.stderr)
        return 2

    experiment = EXPERIMENTS.get(args.name)
    if experiment is None:
        return bad(f"unknown experiment {args.name!r}; choose one of: {', '.join(EXPERIMENTS)}")
    if args.seed is not None and args.seed < 0:
        return bad(f"--seed must be >= 0; got {args.seed}")
    if args.seeds < 1:
        return bad(f"--seeds must be >= 1; got {args.seeds}")
    if args.jobs < 1:
        return bad(f"--jobs must be >= 1; got {args.jobs}")
    out = None
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            return bad(f"--out {out}: exists and is not a directory")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return bad(f"--out {out}: cannot create it: {exc}")
    try:
        overrides = _overrides(args.set)
        with tempfile.TemporaryDirectory(prefix="labdrone-experiment-") as tmp:  # validate before flying
            scenario = load_scenario(experiment.scenario, overrides)
            scenario.write_lab(tmp)
        first = args.seed if args.seed is not None else scenario.settings.get("seed", DEFAULT_SEED)
        if isinstance(first, bool) or not isinstance(first, int) or first < 0:
            raise ExperimentError(f"{experiment.scenario}: experiment.seed: expected an integer >= 0; got {first!r}")
    except ExperimentError as exc:
        return bad(str(exc))
    task = functools.partial(seed_task, experiment.name, None if out is None else str(out), overrides)
    seeds = list(range(first, first + args.seeds))
    if len(seeds) == 1 and args.ray is None:
        rows = [task(seeds[0])]
    else:
        from labdrone.executive.campaign import CampaignError, run_seeds

        try:
            rows = run_seeds(task, seeds, jobs=args.jobs, ray_address=args.ray, progress=sys.stderr)
        except CampaignError as exc:
            return bad(str(exc))
    table = format_table(experiment, rows)
    if out is not None:
        (out / "table.md").write_text(table, encoding="utf-8")
        (out / "table.json").write_text(json.dumps({"experiment": experiment.name,
                                                    "thesis_result": experiment.thesis_result, "rows": rows},
                                                   indent=1) + "\n", encoding="utf-8")
    print(json.dumps(rows, indent=1) if args.json else table, end="" if not args.json else "\n")
    return 0 if all(r.get("success") for r in rows) else 1
