"""The inspection mission flown over the AR.Drone 2.0 protocol, judged by the emulator's ground truth.

The emulator (``python -m labdrone.drone.ardrone2.emulator``) runs the simulator behind the
drone's own wire protocol on loopback: AT commands, full navdata, PaVE/H.264 video with the lab's
modelled video delay and lens distortion. ``labdrone run --drone ardrone`` flies the map-less
mission against it with the real-camera tracker settings, as it would fly the real drone. The
thesis' criteria (§3.8.2; ``benchmarks/campaign.py``) are checked on the emulator's ground truth,
read over its side channel (`labdrone.drone.ardrone2.truth_channel`): the run's summary scores it
(centred within 5 cm and 5 deg for >= 90 % of the inspection) and the test reads the final pose
itself (landed within 10 cm of the pad centre).

Real time: about 55 s of flight with an 8 s inspection (take-off 3 s, search 10 s, inspection,
backing away 5 s, home 8 s, pad 8 s, landing 2 s) plus ~5 s to start the emulator: the test took
60-65 s, also beside a 2-job simulator campaign and two CPU-bound processes on 2 cores (load 8).
Margins for a loaded CI machine, measured over the protocol: the hold stayed centred 100 % of every
inspection (median error 0.7-1.3 cm here; 0.9-1.0 cm over 20 s inspections with three CPU-bound
processes beside it, where the executive missed ticks for 5-8 s of a 22-27 s inspection) against
the 90 % asked; the landings of 24 runs were 1.7-7.1 cm from the centre against the 10 cm asked.
A loaded machine slows the ticks (11-24 Hz here at a load of 6-8); the inspection counts a tick as
seen centred on an image up to the measured video latency + the tick period + 0.1 s old, so an 8 s
inspection took 8.1 s of flight (with a fixed 0.2 s it took 22-29 s: half the ticks were not
counted), and the tree allows for more (timeout 2 x 8 + 30 s); the run is given 200 s and the test
240 s before they count as failed.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest

from labdrone.drone.ardrone2.truth_channel import TRUTH_PORT_OFFSET, fetch_truth
from labdrone.drone.types import ControlState
from labdrone.lab import default_lab_path, load_lab

pytestmark = [pytest.mark.slow, pytest.mark.network]

TREE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "trees", "inspect_instrument.xml")
INSPECT_S = 8.0
CENTRED_FRACTION = 0.90  # thesis / campaign: centred for 90 % of the inspection
LANDING_M = 0.10
RUN_LIMIT_S = 200.0


def test_inspection_over_the_protocol_meets_the_thesis_criteria(emulator, tmp_path):
    """Take-off, map-less localisation, the instrument found, held centred (ground truth: >= 90 % of
    the inspection within 5 cm and 5 deg), home, the pad found, landed within 10 cm of its centre."""
    base = emulator
    record = tmp_path / "record"
    env = dict(os.environ, LABDRONE_ARDRONE_HOST="127.0.0.1", LABDRONE_ARDRONE_PORT_BASE=str(base))
    env.pop("LABDRONE_EMULATOR_TRUTH", None)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", "from labdrone.executive.cli import main; raise SystemExit(main())",
         "run", TREE, "--drone", "ardrone", "--inspect-s", f"{INSPECT_S:g}", "--max-time", f"{RUN_LIMIT_S:g}",
         "--record", str(record), "--quiet"],
        env=env, capture_output=True, text=True, timeout=RUN_LIMIT_S + 40.0, check=False)
    wall_s = time.monotonic() - t0
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "mission completed: success" in out, out

    summary = json.loads((record / "mission.json").read_text())["summary"]
    # the summary's ground-truth figures come from the emulator's side channel
    assert not math.isnan(summary["centred_fraction"]), out
    assert summary["inspection_s"] >= INSPECT_S
    # ticks on a late video still count (8.1 s on a load of 8; with a fixed 0.2 s age limit 22-29 s)
    assert summary["inspection_s"] <= 2.0 * INSPECT_S, summary
    assert summary["centred_fraction"] >= CENTRED_FRACTION, (summary, out)
    assert summary["landed"] is True and summary["landing_error_m"] <= LANDING_M, (summary, out)
    assert "held centred" in out and "from the pad centre" in out

    # the test's own look at the truth: the drone is down, on the pad
    truth = fetch_truth(("127.0.0.1", base + TRUTH_PORT_OFFSET), now=time.monotonic)
    assert truth.control_states[-1] == ControlState.LANDED
    pad = load_lab(default_lab_path()).pad.center_m
    final = truth.states[-1]
    assert math.hypot(final[0] - pad[0], final[1] - pad[1]) <= LANDING_M
    assert math.hypot(final[0] - pad[0], final[1] - pad[1]) == pytest.approx(summary["landing_error_m"], abs=0.01)
    print(f"protocol mission: {wall_s:.0f} s wall, inspection {summary['inspection_s']:.1f} s, centred "
          f"{100 * summary['centred_fraction']:.0f} % (median {100 * summary['median_centre_error_m']:.1f} cm), "
          f"landed {100 * summary['landing_error_m']:.1f} cm from the pad centre")
