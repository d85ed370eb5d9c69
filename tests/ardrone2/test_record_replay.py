"""A flight's raw record (``labdrone run --drone ardrone --record DIR``) and its replay offline
(``labdrone replay DIR``): the capture reads back with the decoding tools, the replay drone hands
over exactly what the client did, a mission replayed gives the flight's trajectory, and bad
records are refused with exit status 2."""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict

import numpy as np
import pytest

from labdrone.drone.ardrone2 import (
    ArDroneClient,
    ArDroneEmulator,
    ArDroneLink,
    EmulatorPorts,
)
from labdrone.drone.ardrone2.recording import (
    CAPTURE_NAME,
    MANIFEST_NAME,
    TICKS_NAME,
    RawRecorder,
)
from labdrone.drone.ardrone2.replay import (
    RecordError,
    ReplayClock,
    ReplayDrone,
    load_record,
)
from labdrone.drone.types import CameraId
from labdrone.executive import navdata_command, replay_command, video_command
from labdrone.executive.clock import WallClock
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
RATE_HZ = 30.0
TICKS = 75  # 2.5 s of the tick loop
SWITCH_AT = 40  # the tick that selects the bottom camera


def _run_arguments(tree: str) -> dict:
    return {"tree": tree, "tree_id": None, "lab": str(default_lab_path()), "instrument": None, "inspect_s": None,
            "entries": [], "rate_hz": RATE_HZ, "max_time": None, "seed": 0, "drone": "ardrone"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """2.5 s of the client against the in-process emulator (full navdata, video, a camera switch)
    with a recorder, driven like the tick loop: (record dir, per tick the samples and the frame
    the client returned, the link's counters)."""
    directory = str(tmp_path_factory.mktemp("raw"))
    lab = load_lab(default_lab_path())
    emu = ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=13).start()
    p = emu.ports
    recorder = RawRecorder(directory, run=_run_arguments(os.path.join(ROOT, "trees", "demo.xml")))
    clock = recorder.wrap_clock(WallClock())
    client = ArDroneClient(clock=clock, lab=lab, session_id=0x5EED, recorder=recorder,
                           link=ArDroneLink(host="127.0.0.1", at_port=p.at, navdata_port=p.navdata, video_port=p.video))
    polled, frames = [], []
    try:
        t0 = clock.now()
        for k in range(TICKS):
            clock.sleep_until(t0 + k / RATE_HZ)
            clock.now()
            polled.append(client.poll_navdata())
            frames.append(client.latest_frame())
            if k == SWITCH_AT:
                client.select_camera(CameraId.BOTTOM)
    finally:
        client.close()
        emu.close()
    return directory, polled, frames, asdict(client.stats())


def _tool(module, argv, capsys):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    code = module.run(parser.parse_args(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_the_recorded_capture_decodes_with_the_navdata_and_video_tools(recorded, capsys):
    """``labdrone navdata`` / ``labdrone video`` on drone.pcapng: one packet per datagram the
    client received (accepted + stale + malformed), every one decoded; as many decoded frames as
    the client decoded in flight."""
    directory, _, _, stats = recorded
    with open(os.path.join(directory, MANIFEST_NAME), encoding="utf-8") as fh:
        manifest = json.load(fh)
    assert manifest["complete"] is True and manifest["counts"]["unmatched"] == 0
    received = stats["navdata_received"] + stats["navdata_stale"] + stats["navdata_malformed"]
    assert manifest["counts"]["navdata_datagrams"] == received > 300  # ~200 Hz for 2.5 s
    code, out, err = _tool(navdata_command, [os.path.join(directory, CAPTURE_NAME), "--json", "--summary"], capsys)
    assert code == 0, err
    summary = json.loads(out.splitlines()[-1])
    assert summary["kind"] == "pcapng" and summary["packets"] == received
    assert summary["decoded"] == received and summary["malformed"] == 0
    code, out, err = _tool(video_command, [os.path.join(directory, CAPTURE_NAME), "--json", "--summary"], capsys)
    assert code == 0, err
    summary = json.loads(out.splitlines()[-1])
    assert summary["kind"] == "pcapng" and summary["decoded"] == stats["video_frames"] > 20
    assert summary["dropped_headers"] == 0 and summary["garbage_bytes"] == 0


def test_the_replay_drone_hands_over_what_the_client_returned(recorded):
    """Driven through the same waits, the replay drone returns, poll by poll, samples equal field
    for field (exact floats: same bytes, same decoding, same receive times) and frames with equal
    times, camera, number and pixels; the replay clock gives back every reading, none missing."""
    directory, polled, frames, _ = recorded
    record = load_record(directory)
    clock = ReplayClock(record.segments)
    drone = ReplayDrone(record, clock)
    t0 = clock.now()
    for k in range(TICKS):
        clock.sleep_until(t0 + k / RATE_HZ)
        clock.now()
        assert drone.poll_navdata() == polled[k], f"tick {k}"
        got, want = drone.latest_frame(), frames[k]
        assert (got is None) == (want is None), f"tick {k}"
        if want is not None:
            assert (got.t_capture, got.t_received, got.camera, got.seq) == \
                (want.t_capture, want.t_received, want.camera, want.seq), f"tick {k}"
            assert np.array_equal(got.image, want.image), f"tick {k}"
        if k == SWITCH_AT:
            drone.select_camera(CameraId.BOTTOM)
    assert clock.mismatches == 0 and drone.missing == 0
    assert any(f is not None and f.camera == CameraId.BOTTOM for f in frames[SWITCH_AT + 5:])
    assert drone.commands["select_camera"] == 1


def _copy(recorded, tmp_path):
    target = tmp_path / "record"
    shutil.copytree(recorded[0], target)
    return target


def test_a_record_cut_short_is_read_and_the_cut_counted(recorded, tmp_path):
    """An abrupt end leaves half a pcapng block and half a ticks line: both are dropped and
    counted, everything before them is kept."""
    target = _copy(recorded, tmp_path)
    whole = load_record(str(target))
    capture, ticks = target / CAPTURE_NAME, target / TICKS_NAME
    capture.write_bytes(capture.read_bytes()[:-30])
    ticks.write_text(ticks.read_text()[:-25])
    cut = load_record(str(target))
    assert cut.truncated == {"pcapng_blocks": 1, "ticks_lines": 1}
    assert len(cut.segments) == len(whole.segments) - 1
    assert len(cut.datagrams) + len(cut.chunks) >= len(whole.datagrams) + len(whole.chunks) - 1


@pytest.mark.parametrize("damage, message", [
    ("no_ticks", "drone_ticks.jsonl: missing"),
    ("no_capture", "drone.pcapng: missing"),
    ("garbage_capture", "not a little-endian pcapng file"),
    ("bad_rate", "field 'rate_hz' must be a finite number > 0"),
    ("bad_delay", "field 'video_delay_s' must be a delay in [0, 5) s; got 7.5"),
    ("delay_not_a_number", "drone: field 'navdata_delay_s' must be a number; got 'fast'"),
    ("bad_format", "field 'format' must be"),
    ("manifest_not_json", "drone_manifest.json: not valid JSON"),
    ("no_tree", "field run.tree: no tree file"),
])
def test_a_bad_record_is_refused_with_exit_status_2(recorded, tmp_path, capsys, damage, message):
    """Missing files, a corrupt capture, a manifest with a bad field: a message naming the file
    and the field, exit status 2, nothing flown."""
    target = _copy(recorded, tmp_path)
    manifest_path = target / MANIFEST_NAME
    manifest = json.loads(manifest_path.read_text())
    if damage == "no_ticks":
        (target / TICKS_NAME).unlink()
    elif damage == "no_capture":
        (target / CAPTURE_NAME).unlink()
    elif damage == "garbage_capture":
        (target / CAPTURE_NAME).write_bytes(b"this is not a capture" * 10)
    elif damage == "manifest_not_json":
        manifest_path.write_text("{not json")
    else:
        if damage == "bad_rate":
            manifest["run"]["rate_hz"] = -30
        elif damage == "bad_delay":
            manifest["drone"]["video_delay_s"] = 7.5
        elif damage == "delay_not_a_number":
            manifest["drone"]["navdata_delay_s"] = "fast"
        elif damage == "bad_format":
            manifest["format"] = "something else"
        elif damage == "no_tree":
            manifest["run"]["tree"] = str(tmp_path / "gone.xml")
        manifest_path.write_text(json.dumps(manifest))
    code, out, err = _tool(replay_command, [str(target), "--out", str(tmp_path / "out")], capsys)
    assert code == 2, (out, err)
    assert message in err and err.startswith("labdrone replay: "), err
    assert not (tmp_path / "out").exists()
    if damage not in ("no_tree",):
        with pytest.raises(RecordError):
            load_record(str(target))


# -- a mission flown, then replayed -----------------------------------------------------------------

# Take-off, the pad fix (bottom camera, pad tracker), the instrument searched and placed (front
# camera, instrument tracker), landing: both cameras, both trackers, the estimator on full
# navdata and homography poses, in ~20 s of flight.
DETECT_THEN_LAND = """<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="DetectThenLand">
  <include path="{localisation}"/>
  <BehaviorTree ID="DetectThenLand">
    <Sequence name="detect_then_land">
      <Timeout msec="3000"><RetryUntilSuccessful num_attempts="-1"><NavdataAlive max_age="0.5"/></RetryUntilSuccessful></Timeout>
      <SetStage stage="INITIALISE"/>
      <TakeOff timeout="8"/>
      <SubTree ID="StartLocalisation"/>
      <SetStage stage="DETECT"/>
      <SearchInstrument instrument="{{@instrument}}" distance="2.8" sweep_deg="60" step_deg="20"/>
      <SubTree ID="PlaceInstrumentLandmark"/>
      <SetStage stage="LAND"/>
      <Land timeout="10"/>
    </Sequence>
  </BehaviorTree>
</root>
"""
RUN_LIMIT_S = 90.0
# The replay hands the estimator the same samples, the trackers the same decoded images and every
# behaviour the same clock readings, and everything downstream is single-threaded numpy/OpenCV:
# the trajectory is expected bit-identical (measured: 0.0). 1e-6 m / 1e-6 rad is the brief's
# bound; anything above it means a nondeterministic step, not rounding.
POSE_TOL = 1e-6


def _cli(*argv, env=None, timeout):
    return subprocess.run([sys.executable, "-c", "from labdrone.executive.cli import main; raise SystemExit(main())",
                           *argv], env=env, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.slow
def test_a_replayed_flight_gives_the_flights_trajectory_ticks_and_stages(emulator, tmp_path):
    """Fly the detect-then-land mission over the protocol with --record, replay the record: same
    tick count and times, estimated pose per tick within 1e-6 m / rad (bit-identical in fact),
    same stages at the same times, same outcome, the replay on the flight's path call for call."""
    tree = tmp_path / "detect_then_land.xml"
    tree.write_text(DETECT_THEN_LAND.format(localisation=os.path.join(ROOT, "trees", "mission", "localisation.xml")))
    record, out = tmp_path / "record", tmp_path / "replay"
    env = dict(os.environ, LABDRONE_ARDRONE_HOST="127.0.0.1", LABDRONE_ARDRONE_PORT_BASE=str(emulator))
    t0 = time.monotonic()
    live = _cli("run", str(tree), "--drone", "ardrone", "--max-time", f"{RUN_LIMIT_S:g}", "--record", str(record),
                "--quiet", env=env, timeout=RUN_LIMIT_S + 40.0)
    t_live = time.monotonic() - t0
    assert live.returncode == 0 and "mission completed: success" in live.stdout, live.stdout + live.stderr
    t0 = time.monotonic()
    again = _cli("replay", str(record), "--out", str(out), "--json", timeout=RUN_LIMIT_S + 40.0)
    t_replay = time.monotonic() - t0
    assert again.returncode == 0, again.stdout + again.stderr
    report = json.loads(again.stdout)
    counts = report["replay"]
    assert counts["clock_mismatches"] == 0 and counts["missing"] == 0, counts
    assert counts["frames_handed"] > 20 and counts["navdata_samples_handed"] > 1000, counts
    assert counts["commands_discarded"]["takeoff"] == 1 and counts["commands_discarded"]["select_camera"] >= 1

    a, b = np.load(record / "mission.npz"), np.load(out / "mission.npz")
    assert len(a["t"]) == len(b["t"]) > 100
    assert np.array_equal(a["t"], b["t"])
    for col in ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz"):
        err = np.max(np.abs(a[col] - b[col]))
        assert err <= POSE_TOL, (col, err)
    for col in ("stage", "source", "track"):
        assert np.array_equal(a[col], b[col]), col
    flight, replayed = (json.loads((d / "mission.json").read_text()) for d in (record, out))
    assert [s for _, s in flight["stage_log"]] == ["IDLE", "INITIALISE", "DETECT", "LAND"]
    assert replayed["stage_log"] == flight["stage_log"]
    assert replayed["summary"]["outcome"] == flight["summary"]["outcome"] == "completed"
    stops = [[json.loads(line) for line in (d / "flight_record.jsonl").read_text().splitlines()
              if '"event": "stop"' in line] for d in (record, out)]
    assert stops[0] == stops[1] and stops[0][0]["ticks"] == len(a["t"])
    print(f"flight {t_live:.1f} s wall, replay {t_replay:.1f} s wall, {len(a['t'])} ticks, "
          f"max pose difference {max(np.max(np.abs(a[c] - b[c])) for c in ('x', 'y', 'z', 'yaw')):.3g}")
