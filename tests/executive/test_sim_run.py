"""The demo mission flown against the simulator through the CLI (integration with drone.sim)."""

import json
import os

import pytest

from labdrone.executive.cli import main

DEMO = os.path.join(os.path.dirname(__file__), "..", "..", "labdrone", "trees", "demo.xml")


@pytest.mark.slow
def test_demo_flies_in_the_simulator(tmp_path, capsys):
    """`labdrone run trees/demo.xml --drone sim` takes off, hovers about 3 s and lands (exit 0)."""
    assert main(["run", DEMO, "--drone", "sim", "--record", str(tmp_path)]) == 0
    lines = [json.loads(x) for x in (tmp_path / "flight_record.jsonl").read_text().splitlines()]
    done = {x["node"]: x["t"] for x in lines if x.get("new") == "SUCCESS"}
    assert done["TakeOff"] < done["Hover"] < done["Land"]
    hover_start = next(x["t"] for x in lines if x.get("node") == "Hover" and x.get("new") == "RUNNING")
    assert done["Hover"] - hover_start == pytest.approx(3.0, abs=1 / 30 + 1e-9)  # one tick of slack
    assert "success: root SUCCESS" in capsys.readouterr().out
