"""The experiments' scenario files and what every experiment shares: the flight, a shadow estimator,
the tracking episodes and the table.

A scenario (``labdrone/trees/experiments/NAME.toml``) has two tables:

- ``[experiment]``: ``tree`` (relative to the scenario file), ``inspect_s``, ``max_time_s`` and
  the experiment's own measurement settings (each module reads its keys, with defaults);
- ``[lab]``: keys of the lab description (`labdrone.lab`), laid over the shipped
  ``trees/lab.toml``: tables merge key by key, an array of tables whose items have a ``name``
  (``[[lab.instruments]]`` with ``name = "oscilloscope"``) merges into the item of that name, any
  other value (``[[lab.sim.kicks]]``) replaces the shipped one.

The merged description is written as a lab file (relative file paths made absolute) and validated by the
lab loader like any other, so a scenario can only use keys the lab description has.
``overrides`` (``KEY=VALUE``, the CLI's ``--set``) change one key of either table by its dotted
name (``lab.sim.slam.planar_lost_share=0.08``, ``experiment.inspect_s=40``; a key that starts with
neither is a lab key, as ``labdrone campaign --set`` writes them: ``sim.wind.gust_std_m_s=0.1``); the
value is read as TOML (a number, ``true``, ``[1, 2]``) and as a string when it is not valid TOML. An
``experiment.KEY`` must be one the scenario file sets (a misspelt setting is refused, not ignored);
lab keys are checked by the lab loader.
"""

from __future__ import annotations

import copy
import math
import re
import tempfile
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labdrone.lab import LabConfigError, default_lab_path, load_lab
from labdrone.lab.overrides import absolute_paths, dump_toml, parse_override

__all__ = ["SCENARIO_DIR", "ExperimentError", "Scenario", "load_scenario", "fly", "track_episodes",
           "settled_after", "markdown_table", "num"]

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "trees" / "experiments"


class ExperimentError(ValueError):
    """A scenario file or an override is not usable (the message names it and what was expected)."""


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: its file, the ``[experiment]`` settings and the merged lab document."""

    path: Path
    settings: dict[str, Any]
    lab_doc: dict[str, Any]

    def get(self, key: str, default: Any) -> Any:
        """An ``[experiment]`` setting, ``default`` when absent; a number setting must be a number."""
        value = self.settings.get(key, default)
        if isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ExperimentError(f"{self.path}: experiment.{key}: expected a number; got {value!r}")
            return float(value)
        return value

    @property
    def tree(self) -> str:
        tree = self.settings.get("tree")
        if not isinstance(tree, str):
            raise ExperimentError(f"{self.path}: experiment.tree: expected the tree file (a string); got {tree!r}")
        path = (self.path.parent / tree).resolve()
        if not path.is_file():
            raise ExperimentError(f"{self.path}: experiment.tree: {path} does not exist")
        return str(path)

    def write_lab(self, directory: str | Path) -> str:
        """Write the merged lab description into ``directory``; returns its path (validated)."""
        path = Path(directory) / "lab.toml"
        text = dump_toml(self.lab_doc)
        path.write_text(f"# {self.path.name} laid over the shipped lab (labdrone experiment)\n" + text,
                        encoding="utf-8")
        try:
            load_lab(path)
        except LabConfigError as exc:
            raise ExperimentError(f"{self.path}: [lab]: {exc}") from None
        return str(path)


def _merge(base: Any, extra: Any, where: str) -> Any:
    if isinstance(base, dict) and isinstance(extra, dict):
        out = dict(base)
        for k, v in extra.items():
            out[k] = _merge(base[k], v, f"{where}.{k}") if k in base else copy.deepcopy(v)
        return out
    if (isinstance(base, list) and isinstance(extra, list) and extra and all(isinstance(i, dict) for i in extra)
            and all(isinstance(i, dict) and "name" in i for i in base + extra)):
        out = [copy.deepcopy(i) for i in base]
        names = [i["name"] for i in out]
        for item in extra:
            if item["name"] in names:
                k = names.index(item["name"])
                out[k] = _merge(out[k], item, f"{where}[{item['name']}]")
            else:
                out.append(copy.deepcopy(item))
        return out
    return copy.deepcopy(extra)


def _set_dotted(doc: dict[str, Any], dotted: str, value: Any, where: str) -> None:
    keys = dotted.split(".")
    node = doc
    for k in keys[:-1]:
        nxt = node.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise ExperimentError(f"{where}: {dotted}: {k} is not a table")
        node = nxt
    node[keys[-1]] = value


def load_scenario(path: str | Path, overrides: Mapping[str, str] | None = None) -> Scenario:
    """Read a scenario file, apply ``overrides`` and lay its ``[lab]`` over the shipped lab."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExperimentError(f"{p}: scenario file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{p}: not valid TOML: {exc}") from None
    unknown = set(doc) - {"experiment", "lab"}
    if unknown:
        raise ExperimentError(f"{p}: unknown top-level tables {sorted(unknown)}; expected [experiment] and [lab]")
    for key, text in (overrides or {}).items():
        if not re.fullmatch(r"[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)+", key):
            raise ExperimentError(f"--set {key}={text}: expected experiment.KEY=VALUE or [lab.]SECTION.KEY=VALUE")
        dotted = key if key.split(".")[0] in ("experiment", "lab") else f"lab.{key}"
        if dotted.startswith("experiment."):
            known = sorted(doc.get("experiment", {}))
            if dotted.count(".") != 1 or dotted.split(".")[1] not in known:
                raise ExperimentError(f"--set {key}={text}: {p.name} has no setting {dotted}; "
                                      f"its [experiment] keys are {', '.join(known)}")
        _set_dotted(doc, dotted, parse_override(f"{key}={text}")[1], f"--set {key}")
    shipped = default_lab_path()
    base = tomllib.loads(shipped.read_text(encoding="utf-8"))
    lab = _merge(base, doc.get("lab", {}), "lab")
    return Scenario(p.resolve(), dict(doc.get("experiment", {})), absolute_paths(lab, shipped.parent))


# ---------------------------------------------------------------------------------- the flight
def fly(scenario: Scenario, seed: int, out_dir: str | None, *,
        before_tick: Callable[[Any], Callable[[float], None]] | None = None) -> Any:
    """Fly the scenario's tree on its lab with ``seed``; a flight record in ``out_dir`` when given
    (``labdrone report out_dir`` draws it). Returns the `MissionRun`."""
    from labdrone.executive.mission_run import fly_mission
    from labdrone.executive.mission_session import MissionSetup

    setup = MissionSetup(inspect_s=scenario.get("inspect_s", 20.0))
    max_time = scenario.get("max_time_s", 300.0)
    tree = scenario.tree
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="labdrone-experiment-") as tmp:
        lab = scenario.write_lab(out_dir if out_dir is not None else tmp)
        return fly_mission(tree, seed=seed, lab_path=lab, setup=setup, max_time=max_time, record=out_dir,
                           before_tick=before_tick)


def inspection(run: Any) -> tuple[float, float]:
    """(start, end) clock times (s) of the inspection; end = the last row if it did not end."""
    events = run.mission.log.events
    start = next((t for t, k, _ in events if k == "inspect_start"), math.nan)
    end = next((t for t, k, _ in events if k == "inspect_end"), run.mission.log.rows[-1][0])
    return float(start), float(end)


def track_episodes(run: Any, t_from: float, t_to: float) -> list[tuple[float, float, int]]:
    """Tracking losses in [t_from, t_to]: (t lost, t found again (inf if never), frames lost), from
    the mission's per-tick record (one tick per video frame, 30 Hz)."""
    rows = [(r[0], r[18]) for r in run.mission.log.rows if t_from <= r[0] <= t_to]
    out, start, n = [], None, 0
    for t, status in rows:
        lost = status == "lost"
        if lost and start is None:
            start, n = t, 0
        if lost:
            n += 1
        elif start is not None:
            out.append((start, t, n))
            start = None
    if start is not None:
        out.append((start, math.inf, n))
    return out


def settled_after(err: np.ndarray, t_from: float, *, metres: float, degrees: float, hold_s: float) -> float:
    """First time (s) >= ``t_from`` from which the `view_errors` rows ``err`` stay within
    ``metres`` (3-D) and ``degrees`` for ``hold_s``; inf if never."""
    sel = err[err[:, 0] >= t_from]
    ok = (sel[:, 3] <= metres) & (sel[:, 2] <= degrees)
    if len(sel) < 2:
        return math.inf
    dt = float(np.median(np.diff(sel[:, 0])))
    hold = max(1, int(round(hold_s / dt)))
    for k in range(len(sel) - hold + 1):
        if ok[k:k + hold].all():
            return float(sel[k, 0])
    return math.inf


def num(v: Any, digits: int = 3) -> Any:
    """A JSON-able number: rounded float, None for NaN/inf."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    v = float(v)
    return round(v, digits) if math.isfinite(v) else None


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table."""
    def cell(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "NO"
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)
