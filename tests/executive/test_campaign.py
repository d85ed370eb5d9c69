"""`labdrone.executive.campaign`: `run_seeds` (in-process, process pool, Ray), the seed list,
the lab overrides of ``--set``, and the ``labdrone campaign`` command (bad input, JSON/CSV out).

The flights (marked slow) are short: the inspect-then-land test tree with a 3 s inspection, 2
seeds. A local Ray of 2 CPUs is started (and stopped) by `run_seeds` in the test; the same flights through
Ray and through the process pool must give identical rows (the simulator is seeded and runs on
its own clock: nothing but the wall time may differ, so the figures are compared exactly).
"""

from __future__ import annotations

import csv
import json
import os
import socket
import time
from pathlib import Path

import pytest

from labdrone.executive.campaign import (
    RAY_CONNECT_TIMEOUT_S,
    CampaignError,
    error_row,
    parse_seed_list,
    run_seeds,
)
from labdrone.executive.campaign.tasks import MissionTask, campaign_figures
from labdrone.executive.cli import main as labdrone_main
from labdrone.lab import LabConfigError, default_lab_path, load_lab
from labdrone.lab.overrides import (
    apply_overrides,
    dump_toml,
    lab_with_overrides,
    parse_override,
)

SHORT_TREE = str(Path(__file__).resolve().parents[1] / "mission" / "data" / "inspect_then_land.xml")
INSPECT_S = 3.0
SEEDS = [1, 2]


def square_or_fail(seed: int) -> dict:
    """A cheap task: seed 3 raises, seed 4 returns no verdict, seed 6 kills its worker process."""
    if seed == 3:
        raise RuntimeError("bad seed")
    if seed == 4:
        return {"seed": seed, "value": 16}
    if seed == 6:
        os._exit(7)
    return {"seed": seed, "success": seed % 2 == 0, "value": seed * seed}


# -- run_seeds ---------------------------------------------------------------------------------


def test_run_seeds_in_process_keeps_seed_order_and_turns_errors_into_rows():
    rows = run_seeds(square_or_fail, [5, 1, 2, 3, 4])
    assert [r["seed"] for r in rows] == [5, 1, 2, 3, 4]
    assert [r["success"] for r in rows] == [False, False, True, False, False]
    assert [r.get("value") for r in rows[:3]] == [25, 1, 4]
    assert rows[3]["error"].startswith("RuntimeError: bad seed")
    assert "no 'success' key" in rows[4]["error"] and rows[4]["value"] == 16


def test_run_seeds_pool_survives_a_worker_that_dies(tmp_path, monkeypatch):
    """Seed 6 kills its process: its row fails with the reason, every other seed's row is the
    in-process one; the progress stream has one line per seed."""
    # The pool's workers are spawned: they import the task's module by name, and this test
    # module is importable as tests.executive.test_campaign from the repository root only.
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2]))
    seeds = [6, 5, 2, 3, 8]
    with open(tmp_path / "progress.txt", "w", encoding="utf-8") as progress:
        rows = run_seeds(square_or_fail, seeds, jobs=2, progress=progress)
    assert [r["seed"] for r in rows] == seeds
    assert rows[0] == {"seed": 6, "success": False, "error": rows[0]["error"]}
    assert "worker process died" in rows[0]["error"]
    assert rows[1:] == run_seeds(square_or_fail, seeds[1:])
    lines = (tmp_path / "progress.txt").read_text(encoding="utf-8").splitlines()
    assert len(lines) == len(seeds) and lines[-1].startswith("campaign: 5/5 seeds, 2 ok")


@pytest.mark.parametrize("kwargs, match", [(dict(jobs=0), "jobs must be an integer >= 1"),
                                           (dict(seeds=[1, 1]), "seeds repeat"),
                                           (dict(seeds=[-1]), "non-negative integers")])
def test_run_seeds_refuses_bad_input(kwargs, match):
    args = dict(seeds=[1], jobs=1) | kwargs
    with pytest.raises(CampaignError, match=match):
        run_seeds(square_or_fail, args.pop("seeds"), **args)


def test_unreachable_ray_address_fails_fast():
    pytest.importorskip("ray")
    port = _free_port()
    t0 = time.monotonic()
    with pytest.raises(CampaignError, match="unreachable"):
        run_seeds(square_or_fail, [1], ray_address=f"127.0.0.1:{port}")
    assert time.monotonic() - t0 < RAY_CONNECT_TIMEOUT_S + 2.0  # the TCP check, not a Ray hang


def test_parse_seed_list():
    assert parse_seed_list("3,7,200-203") == [3, 7, 200, 201, 202, 203]
    assert parse_seed_list(" 5 , 1-2, 2") == [5, 1, 2]
    for bad in ("", "3,,4", "a", "5-3", "1-x", "-2", "1.5"):
        with pytest.raises(CampaignError, match="seed list"):
            parse_seed_list(bad)


def test_campaign_figures_count_and_name_the_failures():
    rows = [{"seed": 1, "success": True, "landing_error_m": 0.02, "centred_fraction": 0.98},
            {"seed": 2, "success": False, "why": "not landed", "landing_error_m": 0.30, "centred_fraction": 0.5},
            {"seed": 3, "success": True, "landing_error_m": 0.04, "centred_fraction": float("nan")},
            error_row(4, "RuntimeError: x")]
    f = campaign_figures(rows)
    assert (f["seeds"], f["successes"]) == (4, 2)
    assert f["failed"] == {"2": "not landed", "4": "RuntimeError: x"}
    assert f["median_landing_error_m"] == pytest.approx(0.04)
    assert f["max_landing_error_m"] == pytest.approx(0.30) and f["min_centred_fraction"] == pytest.approx(0.5)


# -- lab overrides -----------------------------------------------------------------------------


def test_lab_dump_reads_back_equal():
    import tomllib

    for name in ("lab.toml", "lab_markers.toml"):
        data = tomllib.loads((default_lab_path().parent / name).read_text(encoding="utf-8"))
        assert tomllib.loads(dump_toml(data)) == data


def test_overrides_are_applied_and_validated(tmp_path):
    overrides = dict(map(parse_override, ["mission.inspect_s=30", "sim.video.delay_s=0.12",
                                          "instruments[1].width_m=0.3", 'name="variant"']))
    lab = load_lab(lab_with_overrides(default_lab_path(), overrides, tmp_path))
    assert lab.mission.inspect_s == 30.0 and lab.sim.video.delay_s == 0.12
    assert lab.instruments[1].width_m == 0.3 and lab.name == "variant"
    shipped = load_lab(default_lab_path())
    assert lab.instruments[0].template == shipped.instruments[0].template  # relative paths still resolve
    assert apply_overrides({"a": {"b": 1}}, {"a.c": 2}) == {"a": {"b": 1, "c": 2}}


@pytest.mark.parametrize("item, match", [
    ("mission.inspct_s=30", r"mission\.inspct_s: unknown key"),
    ("mission.inspect_s=abc", r"mission\.inspect_s: expected a number"),
    ("sim.video_delay_s=0.12", r"sim\.video_delay_s: unknown key"),
    ("instruments[7].width_m=1", r"instruments\[7\]: no such item"),
    ("name.x=1", "name is not a table"),
])
def test_bad_overrides_name_the_key(tmp_path, item, match):
    with pytest.raises(LabConfigError, match=match):
        lab_with_overrides(default_lab_path(), dict([parse_override(item)]), tmp_path)


# -- the command: bad input --------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("argv, match", [
    (["--seed-list", "1-2,x"], "'x' is not an integer"),
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--tree", "no/such/tree.xml"], "--tree: no such tree file"),
    (["--lab", "no/such/lab.toml"], "lab description not found"),
    (["--set", "mission.inspct_s=30"], "--set: .*mission.inspct_s: unknown key"),
    (["--set", "mission.inspect_s=-1"], r"--set: .*mission.inspect_s: expected a number in \(0.0, 3600.0\]"),
    (["--set", "inspect"], "expected KEY=VALUE"),
    (["--inspect-s", "0"], "--inspect-s: expected a time > 0 s"),
    (["--experiment", "no-such-experiment"], "--experiment: "),
    (["--out", "x"], "--out goes with --experiment"),
])
def test_campaign_bad_input_exits_2_naming_it(capsys, argv, match):
    import re

    t0 = time.monotonic()
    assert labdrone_main(["campaign", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert time.monotonic() - t0 < 10.0  # refused before any flight


def test_unknown_experiment_names_the_known_ones(capsys):
    experiments = pytest.importorskip("labdrone.executive.experiments", reason="the experiments are not there")
    known = sorted(getattr(experiments, "EXPERIMENTS", {}))
    if not known:
        pytest.skip("labdrone.executive.experiments has no EXPERIMENTS yet")
    assert labdrone_main(["campaign", "--quiet", "--experiment", "no-such-experiment"]) == 2
    assert f"unknown experiment 'no-such-experiment'; known: {', '.join(known)}" in capsys.readouterr().err


def test_campaign_unreachable_ray_address_exits_2_fast(capsys):
    pytest.importorskip("ray")
    t0 = time.monotonic()
    assert labdrone_main(["campaign", "--quiet", "--ray", f"127.0.0.1:{_free_port()}"]) == 2
    assert "unreachable" in capsys.readouterr().err
    assert time.monotonic() - t0 < RAY_CONNECT_TIMEOUT_S + 5.0


def test_campaign_ray_auto_without_a_cluster_exits_2(capsys):
    """``--ray auto`` with no Ray running here: refused at once (Ray's own message), not a hang."""
    pytest.importorskip("ray")
    if os.environ.get("RAY_ADDRESS"):
        pytest.skip("RAY_ADDRESS is set: 'auto' would join that cluster")
    t0 = time.monotonic()
    assert labdrone_main(["campaign", "--quiet", "--ray", "auto", "--seed-list", "1"]) == 2
    assert "Ray at 'auto': Could not find any running Ray instance" in capsys.readouterr().err
    assert time.monotonic() - t0 < 60.0  # importing Ray takes a few s under load; a hang is minutes


# -- flights: process pool, Ray, the command ---------------------------------------------------


def _figures(row: dict) -> dict:
    """A row without its wall-clock time (the one thing that depends on where it ran)."""
    return {k: v for k, v in row.items() if k != "wall_s"}


@pytest.fixture(scope="module")
def pool_rows():
    return run_seeds(MissionTask(tree=SHORT_TREE, inspect_s=INSPECT_S), SEEDS, jobs=2)


@pytest.mark.slow
def test_pool_flights_have_the_scorer_figures(pool_rows):
    """Preconditions of the comparisons below: real flights (no error rows), with an inspection
    of the 3 s asked held centred; the test tree lands where it inspected, so the verdict is
    "not landed on the pad" (about 4 m away) — a failure by the thesis' criteria, as it must."""
    for r in pool_rows:
        assert "error" not in r, r
        assert r["outcome"] == "completed" and r["inspection_s"] == pytest.approx(INSPECT_S, abs=0.2)
        assert r["centred_fraction"] >= 0.9 and r["max_error_3d_m"] < 0.05
        assert r["landing_error_m"] > 3.0 and not r["success"] and "from the pad centre" in r["why"]
    assert _figures(pool_rows[0]) != _figures(pool_rows[1])  # the seed matters


@pytest.mark.slow
def test_ray_gives_the_process_pool_rows(pool_rows):
    """The same seeds as Ray tasks on a Ray that `run_seeds` starts here (``"local"``, 2 CPUs,
    no dashboard) and shuts down after: the rows are the process pool's."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'labdrone[cluster]')")
    assert not ray.is_initialized()
    on_ray = run_seeds(MissionTask(tree=SHORT_TREE, inspect_s=INSPECT_S), SEEDS, jobs=2, ray_address="local")
    assert not ray.is_initialized()  # the Ray it started is stopped
    assert [_figures(r) for r in on_ray] == [_figures(r) for r in pool_rows]  # exactly: same seed, same flight


@pytest.mark.slow
def test_campaign_command_writes_json_and_csv(tmp_path, pool_rows, capsys):
    """One seed in this process, through the command: the JSON row equals the pool's (exactly,
    but the wall time), the CSV has the same figures, the table names the failure; exit 1 (a
    seed failed)."""
    out_json, out_csv = tmp_path / "c.json", tmp_path / "c.csv"
    status = labdrone_main(["campaign", "--tree", SHORT_TREE, "--seed-list", str(SEEDS[0]), "--set",
                            f"mission.inspect_s={INSPECT_S}", "--json", str(out_json), "--csv", str(out_csv)])
    assert status == 1
    doc = json.loads(out_json.read_text(encoding="utf-8"))
    assert (doc["seeds"], doc["successes"]) == (1, 0) and list(doc["failed"]) == [str(SEEDS[0])]
    (row,) = doc["per_seed"]
    assert _figures(row) == json.loads(json.dumps(_figures(pool_rows[0])))
    with open(out_csv, newline="", encoding="utf-8") as f:
        (csv_row,) = list(csv.DictReader(f))
    assert float(csv_row["landing_error_m"]) == pytest.approx(row["landing_error_m"], rel=1e-12)
    assert csv_row["success"] == "False"
    captured = capsys.readouterr()
    assert "successes: 0/1" in captured.out and "campaign: 1/1 seeds, 0 ok" in captured.err
