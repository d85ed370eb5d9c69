"""The ``labdrone tune`` command: figures per axis, one JSON object, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from labdrone.autopilot import AXES
from labdrone.autopilot.tune_command import main


def test_json_has_every_axis_and_meets_requirements(capsys):
    """--json prints one object with margins and step figures per axis; shipped gains pass --check."""
    assert main(["--json", "--check"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["axes"]) == set(AXES)
    for axis in AXES:
        a = out["axes"][axis]
        for key in ("phase_margin_deg", "gain_margin_db", "rise_time_s", "overshoot_pct", "settling_time_s",
                    "stable_at_200ms", "max_stable_delay_s"):
            assert key in a, (axis, key)
        assert a["phase_margin_deg"] >= 45.0 and a["stable_at_200ms"] is True
    assert out["requirements"]["met"] is True and out["delay_s"] == pytest.approx(0.1)


def test_text_output_and_check_failure(capsys):
    """The text table names each axis; tum's gains fail --check (x phase margin) with exit 1."""
    assert main(["--gains", "tum", "--check"]) == 1
    text = capsys.readouterr().out
    assert "phase margin" in text and all(f"\n{axis} " in text for axis in AXES)


def test_overrides_and_bad_input(capsys):
    """--set z.kp=... changes one gain; an unknown field exits 2, a malformed one is an argparse error."""
    assert main(["--json", "--set", "z.kp=0.8"]) == 0
    assert json.loads(capsys.readouterr().out)["axes"]["z"]["kp"] == pytest.approx(0.8)
    assert main(["--set", "z.kq=0.8"]) == 2
    assert "kq" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--set", "zkp0.8"])
    assert exc.value.code == 2


def test_simulated_steps_in_json(capsys):
    """--simulate adds the controller's own steps: on tum's model the 1 m x goto overshoots < 2 % and completes."""
    assert main(["--json", "--simulate", "--plant", "model"]) == 0
    steps = json.loads(capsys.readouterr().out)["axes"]["x"]["simulated_steps"]
    goto = next(s for s in steps if s["step"] == 1.0)
    assert goto["overshoot_pct"] < 2.0 and goto["reached_s"] < 6.0


def test_runs_standalone():
    """``python -m labdrone.autopilot.tune_command --delay-ms 150 --plant firmware --check`` runs."""
    proc = subprocess.run(
        [sys.executable, "-m", "labdrone.autopilot.tune_command", "--delay-ms", "150",
         "--plant", "firmware", "--check"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "firmware plant, command delay 150 ms" in proc.stdout
    assert "requirements met" in proc.stdout
