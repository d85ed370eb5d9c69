"""The student's state from the synthetic student's images through the whole chain (thesis ch. 4):
frames -> faces (labdrone.perception.faces) -> cues -> affect (labdrone.estimation), as
``labdrone affect`` and ``labdrone run --student`` run it (labdrone.executive.student).

Every clip is rendered at its script's frame rate (15 fps), none subsampled: the face tracker,
the cue events (0.2 s window, 0.15 s minimum duration) and the head speeds depend on it. The
§4.6.2 clip (150 s, 2250 frames, ~30 s of CPU) is analysed once for the module.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from labdrone.drone.sim.student import (
    SyntheticStudent,
    read_truth,
)
from labdrone.executive.affect_command import decision_timeline
from labdrone.executive.cli import main
from labdrone.executive.clock import SimClock, WallClock
from labdrone.executive.student import (
    StudentService,
    StudentStateEstimator,
    SyntheticSource,
)
from labdrone.lab import default_lab_path, load_lab

ROOT = Path(__file__).resolve().parents[2]
STUDENTS = ROOT / "labdrone" / "trees" / "students"
THESIS = STUDENTS / "thesis_4_6_2.toml"
DEMO = ROOT / "labdrone" / "trees" / "demo.xml"
DEG = 180.0 / math.pi
FPS = 15.0


def _write_script(path: Path, keyframes: list[dict], *, duration_s: float, seed: int,
                  noise_dn: float = 2.5, sway: dict | None = None) -> Path:
    """A student script (TOML) at 0.6 m, 15 fps, the lab webcam's 640x480 f 600 px."""
    first = {"t_s": 0.0, "yaw_deg": 0.0, "pitch_deg": 5.0, "roll_deg": 0.0, "x_m": 0.0, "y_m": 0.02,
             "z_m": 0.6, "au4": 0.0, "smile": 0.0}
    frames = [first | keyframes[0]] + keyframes[1:]
    lines = [f"duration_s = {duration_s}", f"fps = {FPS}", f"seed = {seed}", 'expression_interpolation = "linear"',
             "[camera]", f"noise_sigma_dn = {noise_dn}", "motion_blur = true", "exposure_s = 0.02"]
    if sway:
        lines += ["[sway]"] + [f"{k} = {v}" for k, v in sway.items()]
    for k in frames:
        lines += ["[[keyframe]]"] + [f"{key} = {float(v)}" for key, v in k.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _runs(times: list[float], flags: list[bool]) -> list[tuple[float, float]]:
    """(first, last) time of each run of True."""
    out: list[list[float]] = []
    previous = False
    for t, f in zip(times, flags):
        if f and not previous:
            out.append([t, t])
        if f:
            out[-1][1] = t
        previous = f
    return [(a, b) for a, b in out]


def _affect_rows(capsys, source: Path, out: Path) -> tuple[list[dict], str]:
    """``labdrone affect SOURCE --out OUT.jsonl``: the per-frame rows and the printed summary."""
    assert main(["affect", str(source), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    return [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()], printed


@pytest.fixture(scope="module")
def lab():
    return load_lab(default_lab_path())


@pytest.fixture(scope="module")
def thesis_rows(tmp_path_factory):
    """The §4.6.2 clip through ``labdrone affect --out``: one row per frame, with the script's truth."""
    out = tmp_path_factory.mktemp("thesis") / "thesis_4_6_2.jsonl"
    assert main(["affect", str(THESIS), "--out", str(out), "--quiet"]) == 0
    rows = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert len(rows) == 2250
    return rows


# --------------------------------------------------------------------------------------------
# §4.6.2 from the images
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_thesis_4_6_2_timeline_from_the_images(thesis_rows):
    """§4.6.2 from the rendered frames: flow to 70 s, no decision through the false smile, bored
    for >= 10 s, delighted within 1 s of the real smile at 125 s (the script's times)."""
    t = np.array([r["t"] for r in thesis_rows])
    d = np.array([r["decision"] or "none" for r in thesis_rows])
    truth_smile = np.array([r["truth_smile"] for r in thesis_rows])
    smile = np.array([r["smile"] for r in thesis_rows])
    omega = np.array([r["m_fused[Ω]"] for r in thesis_rows])
    runs = [(a, b, s) for a, b, s in decision_timeline(list(t), list(d)) if b - a >= 0.5 or s != "none"]
    print("decision timeline: " + "; ".join(f"{a:.1f}-{b:.1f} s {s}" for a, b, s in runs))

    # 0-70 s at the screen: flow (measured on every frame; 5 % of undecided frames allowed)
    flow = t <= 70.0
    assert np.mean(d[flow] == "flow") >= 0.95 and set(d[flow]) <= {"flow", "none"}
    # the false smile while staring up (script: smile >= 0.45 from 80.25 to 85.75 s): the detector
    # sees it (so the conflict is the one of the thesis), and the conflict leaves no decision
    false_smile = (t >= 80.0) & (t <= 86.0)
    assert smile[false_smile & (truth_smile >= 0.45)].mean() >= 0.5
    conflict = (t >= 80.25) & (t <= 90.0)
    assert set(d[conflict]) == {"none"}
    assert np.all(omega[(t >= 82.0) & (t <= 86.0)] > 0.5)  # Yager: the conflict went to Ω
    # bored once the 10-s window has filled with the look away (the head turns at 89-95 s, back at
    # 117-121 s): bored on at least 10 s of [90, 122] s (measured 17.6 s), never another state
    # there, and starting before the middle of the segment (measured 101.7 s)
    away = (t >= 90.0) & (t <= 122.0)
    assert set(d[away]) <= {"bored", "none"}
    assert np.sum(d[away] == "bored") / FPS >= 10.0
    first_bored = t[d == "bored"].min()
    assert 95.0 <= first_bored <= 110.0
    assert "bored" not in set(d[t > 122.0])
    # never delighted before the real smile; delighted within 1 s of its onset (truth half-way at
    # 124.8 s): event latency (0.2 s window + 0.15 s minimum duration) plus a frame
    assert "delighted" not in set(d[t < 124.6])
    first_delight = t[(t >= 124.6) & (d == "delighted")].min()
    assert 124.8 <= first_delight <= 125.8
    # held while the smile lasts (to 133 s) and for the 5 s hold; flow again at the end
    assert set(d[(t >= 126.0) & (t <= 132.0)]) == {"delighted"}
    assert set(d[t >= 140.0]) == {"flow"}


@pytest.mark.slow
def test_thesis_4_6_2_smile_onsets_and_no_smile_when_neutral(thesis_rows):
    """On the §4.6.2 frames the 125 s smile is detected within 0.5 s of the script's onset, the
    false smile within 0.75 s, and no smile or AU4 is reported where the script has none."""
    t = np.array([r["t"] for r in thesis_rows])
    truth_smile = np.array([r["truth_smile"] for r in thesis_rows])
    smile = np.array([r["smile"] for r in thesis_rows])
    au4 = np.array([r["au4"] for r in thesis_rows])
    onsets = [a for a, _ in _runs(list(t), list(smile))]
    truth_on = [a for a, _ in _runs(list(t), list(truth_smile >= 0.45))]  # half of the 0.9 / 1.0 plateau
    print(f"smile onsets: truth {[round(x, 2) for x in truth_on]}, detected {[round(x, 2) for x in onsets]}")
    assert len(onsets) == len(truth_on) == 2
    # the real smile faces the screen: 0.2 s window + 0.15 s minimum duration + a frame
    assert 0.0 <= onsets[1] - truth_on[1] <= 0.5
    # the false smile is looked at from 20 degrees below (staring up): its score rises less
    assert 0.0 <= onsets[0] - truth_on[0] <= 0.75
    # no smile where the script has had none for 1 s (the off-hysteresis takes a few frames)
    quiet = np.array([np.all(truth_smile[(t >= ti - 1.0) & (t <= ti)] == 0.0) for ti in t])
    assert not np.any(smile[quiet & (t >= 3.0)])
    assert not np.any(au4)  # the script never lowers the brows


POSE_FACING_DEG = (1.5, 2.0, 1.5)
"""Bounds of the mean |error| (yaw, pitch from the neutral head, roll; deg) facing the screen:
measured 0.35 / 0.9 / 0.55. LM tracking on exact projections of the model is 0.6 deg (Table 4.1
reproduced in tests/perception/faces); dlib's landmarks on the rendered photo add their bias.
The bounds are about twice the measured figures, well under the 15 deg of Ψ_min."""

POSE_AWAY_DEG = (2.0, 7.0, 2.0)
"""Bounds of the mean |error| (yaw, pitch, roll; deg) with the head turned >= 15 deg or raised
>= 10 deg. Pitch: measured 5-6 deg, under-reading the raised head. About 2 deg of it come from
the shape adaptation (eq. 4.3) taking the neutral head, 5 deg nose-down to the webcam on top of
the screen, as facing the camera (a neutral head facing the camera gives 2.4 deg on the same
clip); the rest is dlib's landmarks on the warped photo. The bound is that figure plus 1 deg."""


@pytest.mark.slow
def test_thesis_4_6_2_head_pose_error(thesis_rows):
    """Head pose on the §4.6.2 frames against the script: mean |error| below `POSE_FACING_DEG`
    facing the screen and below `POSE_AWAY_DEG` turned or raised (1474 and 680 frames)."""
    err = _pose_errors([r for r in thesis_rows if r["yaw"] is not None],
                       baseline=[r for r in thesis_rows if r["t"] < 3.0])
    for segment, (e_yaw, e_pitch, e_roll, n) in err.items():
        print(f"§4.6.2 {segment}: {n} frames, mean |error| yaw {e_yaw:.2f}, pitch {e_pitch:.2f}, roll {e_roll:.2f} deg")
    assert err["facing"][3] >= 1000 and err["away"][3] >= 500
    assert all(e < bound for e, bound in zip(err["facing"][:3], POSE_FACING_DEG))
    assert all(e < bound for e, bound in zip(err["away"][:3], POSE_AWAY_DEG))


def _pose_errors(rows: list[dict], *, baseline: list[dict]) -> dict[str, tuple[float, float, float, int]]:
    """Mean |measured - truth| (deg) of yaw, pitch and roll, facing the screen and looking away.

    The pipeline's angles are relative to the neutral head of its baseline (shape adaptation,
    eq. 4.3), the script's to facing the camera: the truth is referred to the baseline's mean
    truth yaw and pitch (the webcam on top of the screen: looking at it is 5 deg nose-down).
    """
    yaw0 = float(np.mean([r["truth_yaw"] for r in baseline]))
    pitch0 = float(np.mean([r["truth_pitch"] for r in baseline]))
    out = {}
    for name, keep in (("facing", lambda y, p: abs(y - yaw0) < math.radians(8) and abs(p - pitch0) < math.radians(5)),
                       ("away", lambda y, p: abs(y - yaw0) >= math.radians(15) or p - pitch0 < math.radians(-10))):
        sel = [r for r in rows if r["t"] >= 3.0 and keep(r["truth_yaw"], r["truth_pitch"])]
        e = np.array([(r["yaw"] - (r["truth_yaw"] - yaw0), r["pitch"] - (r["truth_pitch"] - pitch0),
                       r["roll"] - r["truth_roll"]) for r in sel])
        out[name] = (*(float(v) for v in np.mean(np.abs(e), axis=0) * DEG), len(sel))
    return out


# --------------------------------------------------------------------------------------------
# Head pose on a video, cue onsets on dedicated clips
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_head_pose_error_on_the_synthetic_students_video(tmp_path, capsys):
    """A 24-s clip written as H.264 and read back by ``labdrone affect``: mean |pose error| against
    the written truth below `POSE_FACING_DEG` facing the camera and `POSE_AWAY_DEG` turned to
    +-25 deg or raised 20 deg."""
    script = _write_script(tmp_path / "pose.toml", [
        {"t_s": 0.0}, {"t_s": 6.0, "yaw_deg": 3.0, "pitch_deg": 7.0}, {"t_s": 8.0, "yaw_deg": 0.0, "pitch_deg": 5.0},
        {"t_s": 11.0, "yaw_deg": 25.0, "pitch_deg": 3.0, "roll_deg": 3.0}, {"t_s": 13.0, "yaw_deg": 25.0},
        {"t_s": 15.0, "yaw_deg": 8.0, "pitch_deg": -15.0, "roll_deg": 0.0}, {"t_s": 17.0, "yaw_deg": 8.0},
        {"t_s": 19.0, "yaw_deg": -25.0, "pitch_deg": -5.0, "roll_deg": -3.0}, {"t_s": 21.0, "yaw_deg": -25.0},
        {"t_s": 24.0, "yaw_deg": 0.0, "pitch_deg": 5.0, "roll_deg": 0.0},
    ], duration_s=24.0, seed=11, sway={"yaw_deg": 0.8, "pitch_deg": 0.5, "roll_deg": 0.3, "position_m": 0.002})
    video, truth_csv = tmp_path / "pose.mp4", tmp_path / "pose.csv"
    n = SyntheticStudent.from_script(script).write(video, truth_csv)
    truth = read_truth(truth_csv)
    rows, printed = _affect_rows(capsys, video, tmp_path / "pose.jsonl")
    assert len(rows) == n == 360 and "face in 360 (100 %)" in printed
    for r, tr in zip(rows, truth):
        assert r["t"] == pytest.approx(tr.t, abs=1e-3)  # presentation times are the script's
        r.update(truth_yaw=tr.yaw, truth_pitch=tr.pitch, truth_roll=tr.roll)
    err = _pose_errors(rows, baseline=rows[:45])
    for segment, (e_yaw, e_pitch, e_roll, count) in err.items():
        print(f"video {segment}: {count} frames, mean |error| yaw {e_yaw:.2f}, pitch {e_pitch:.2f}, roll {e_roll:.2f} deg")
    assert err["facing"][3] >= 100 and err["away"][3] >= 60
    assert all(e < bound for e, bound in zip(err["facing"][:3], POSE_FACING_DEG))
    assert all(e < bound for e, bound in zip(err["away"][:3], POSE_AWAY_DEG))


def _cues_of(lab, script: Path, *, until_s: float) -> list:
    """The `StudentStep`s of a script's frames up to ``until_s`` (the path of ``labdrone affect``)."""
    estimator = StudentStateEstimator(lab)
    steps = []
    for frame in SyntheticSource(script):
        if frame.t > until_s:
            break
        steps.append(estimator.step(frame))
    return steps


def test_au4_onset_on_the_confused_student(lab):
    """confused.toml frowns from 8.0 s (half-way at 8.25 s): AU4 is on within 0.5 s of that, and
    neither AU4 nor a smile is reported over the neutral 3-8 s."""
    steps = _cues_of(lab, STUDENTS / "confused.toml", until_s=12.0)
    t = [s.t for s in steps]
    truth_on = next(s.t for s in steps if s.truth.au4 >= 0.45)
    onsets = [a for a, _ in _runs(t, [s.cues.au4 for s in steps])]
    print(f"AU4 onset: truth (half-way) {truth_on:.2f} s, detected {[round(x, 2) for x in onsets]}")
    assert len(onsets) == 1 and 0.0 <= onsets[0] - truth_on <= 0.5
    assert all(s.cues.au4 for s in steps if s.t >= truth_on + 0.5)
    assert not any(s.cues.au4 or s.cues.smile for s in steps if 3.0 <= s.t < 8.0)
    assert steps[-1].result.decision == "confused"


def test_no_cue_on_a_neutral_student_with_noise_and_sway(lab, tmp_path):
    """A neutral student with 6 grey levels of sensor noise and 3-deg sway for 15 s: no smile and
    no AU4 after the baseline, and the decision stays flow."""
    script = _write_script(tmp_path / "neutral.toml", [{"t_s": 0.0}], duration_s=15.0, seed=21, noise_dn=6.0,
                           sway={"yaw_deg": 3.0, "pitch_deg": 2.0, "roll_deg": 1.0, "position_m": 0.005,
                                 "period_s": 3.0})
    steps = _cues_of(lab, script, until_s=15.0)
    scored = [s for s in steps if s.cues.baseline_ready]
    assert len(scored) >= 150 and all(s.cues.face_found for s in steps)
    print(f"neutral with noise: max smile score {np.nanmax([s.cues.smile_score for s in scored]):.3f}, "
          f"max AU4 score {np.nanmax([s.cues.au4_score for s in scored]):.3f} (IOD)")
    assert not any(s.cues.smile or s.cues.au4 for s in scored)
    assert {s.result.decision for s in steps} == {"flow"}


# --------------------------------------------------------------------------------------------
# Bad input through `labdrone affect`
# --------------------------------------------------------------------------------------------


def _affect(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["affect", *args, "--quiet"])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def test_affect_refuses_a_missing_or_unreadable_source(tmp_path, capsys):
    """No such file, bytes that are no video, and a TOML that is no student script: exit 2, one line naming the file."""
    code, _, err = _affect(capsys, str(tmp_path / "nope.mp4"))
    assert code == 2 and "nope.mp4: no such file" in err
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    code, _, err = _affect(capsys, str(junk))
    assert code == 2 and "junk.mp4: cannot be read as a video" in err
    code, _, err = _affect(capsys, str(ROOT / "labdrone" / "trees" / "lab.toml"))
    assert code == 2 and "lab.toml" in err and "duration_s" in err
    code, _, err = _affect(capsys, str(STUDENTS / "confused_short.toml"), "--out", str(tmp_path / "x.txt"))
    assert code == 2 and "expected a .csv or .jsonl file" in err


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory):
    """A 2-s clip of the neutral student as .mp4 and .mkv (H.264), with its frame count."""
    d = tmp_path_factory.mktemp("clips")
    script = _write_script(d / "short.toml", [{"t_s": 0.0}], duration_s=2.0, seed=5)
    student = SyntheticStudent.from_script(script)
    n = student.write(d / "short.mp4", d / "short.csv")
    student.write(d / "short.mkv", d / "short_mkv.csv")
    return d, n


def test_affect_on_a_truncated_video(short_clip, tmp_path, capsys):
    """A video cut at 60 % of its bytes: an MP4 (index at the end) is refused with exit 2, a Matroska
    file gives its first frames (exit 0) and a warning saying where decoding stopped."""
    d, n = short_clip
    for name in ("short.mp4", "short.mkv"):
        data = (d / name).read_bytes()
        (tmp_path / name).write_bytes(data[: int(0.6 * len(data))])
    code, _, err = _affect(capsys, str(tmp_path / "short.mp4"))
    assert code == 2 and "short.mp4" in err
    out_path = tmp_path / "cut.jsonl"
    code, out, err = _affect(capsys, str(tmp_path / "short.mkv"), "--out", str(out_path))
    frames = len(out_path.read_text(encoding="utf-8").splitlines())
    assert code == 0 and 0 < frames < n
    assert f"{frames} frames" in out
    assert f"short.mkv: the video ends after {frames} frames" in err and "truncated" in err
    code, _, err = _affect(capsys, str(d / "short.mkv"))  # the whole file: no warning
    assert code == 0 and "warning" not in err


def _write_frames(path: Path, frames: list[np.ndarray]) -> None:
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=15)
        stream.width, stream.height, stream.pix_fmt = 640, 480, "yuv420p"
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="bgr24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def test_affect_on_a_black_video_and_a_video_without_a_face(tmp_path, capsys):
    """A black clip and a textured clip without a face: exit 0, "face in 0 (0 %)", every row faceless and undecided."""
    rng = np.random.default_rng(7)
    texture = (rng.uniform(0, 255, (48, 64, 3))).astype(np.uint8).repeat(10, 0).repeat(10, 1)
    for name, image in (("black.mp4", np.zeros((480, 640, 3), np.uint8)), ("texture.mp4", texture)):
        _write_frames(tmp_path / name, [image] * 15)
        out_path = tmp_path / (name + ".jsonl")
        code, out, _ = _affect(capsys, str(tmp_path / name), "--out", str(out_path))
        rows = [json.loads(x) for x in out_path.read_text(encoding="utf-8").splitlines()]
        assert code == 0 and "15 frames, face in 0 (0 %)" in out
        assert len(rows) == 15 and not any(r["face"] or r["decision"] for r in rows)


# --------------------------------------------------------------------------------------------
# StudentService beside a mission
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def smiling_script(tmp_path_factory):
    """6 s: neutral, then a smile from 4.0 s (delighted), at the screen."""
    return _write_script(tmp_path_factory.mktemp("smile") / "smile.toml",
                         [{"t_s": 0.0}, {"t_s": 4.0, "smile": 0.0}, {"t_s": 4.3, "smile": 1.0}],
                         duration_s=6.0, seed=31, sway={"yaw_deg": 1.0, "pitch_deg": 0.5})


def _lockstep(lab, script: Path) -> list[tuple[float, float, str, tuple]]:
    """Tick a lockstep StudentService at 30 Hz on a SimClock: (tick t, step t, decision, masses)."""
    clock = SimClock(start=1.0)
    service = StudentService(SyntheticSource(script), StudentStateEstimator(lab), clock=clock, threaded=False)
    fps = service.source.student.script.fps
    out = []
    for k in range(int(7.0 * 30)):
        t = 1.0 + k / 30.0
        clock.advance_to(t)
        service.before_tick(t)
        step = service.latest()
        if step is not None:
            # the newest frame whose capture time the clock has passed, and no later one
            assert step.t <= t - 1.0 + 1e-9 and (step.t + 1.0 / fps > t - 1.0 + 1e-9 or service.finished)
            out.append((t, step.t, step.result.decision or "none", tuple(step.result.fused.masses)))
    service.close()
    assert service.error == "" and service.steps == 90
    return out


def test_student_service_in_lockstep_is_deterministic(lab, smiling_script):
    """Lockstep on a SimClock: each tick sees the newest frame its time has passed; two runs give
    the same decisions and masses at the same ticks, flow then delighted after the smile."""
    first = _lockstep(lab, smiling_script)
    second = _lockstep(lab, smiling_script)
    assert first == second
    changes = [(t, d) for (t, _, d, _), (_, _, d0, _) in zip(first[1:], first) if d != d0]
    print(f"lockstep decisions changed at {[(round(t - 1.0, 2), d) for t, d in changes]}")
    assert first[0][2] == "flow" and first[-1][2] == "delighted"
    assert 4.0 <= next(t for t, _, d, _ in first if d == "delighted") - 1.0 <= 5.0


@pytest.mark.slow
def test_threaded_student_service_never_blocks_the_tick(lab, smiling_script):
    """Threaded with a wall clock: every before_tick returns in < 50 ms while the worker analyses
    the whole clip (the bound is generous; the call only reads a slot under a lock, and the 50 ms
    allow for the worker holding the GIL in dlib on a loaded 2-core machine, still under the
    67 ms between webcam frames)."""
    clock = WallClock()
    service = StudentService(SyntheticSource(smiling_script), StudentStateEstimator(lab), clock=clock, threaded=True)
    durations = []
    deadline = time.monotonic() + 60.0
    try:
        while not service.finished and time.monotonic() < deadline:
            t0 = time.perf_counter()
            service.before_tick(clock.now())
            durations.append(time.perf_counter() - t0)
            time.sleep(1.0 / 30.0)  # the executive's tick period
    finally:
        service.close()
    print(f"threaded before_tick: {len(durations)} calls, max {1e3 * max(durations):.2f} ms, "
          f"median {1e3 * float(np.median(durations)):.3f} ms")
    assert service.finished and service.error == "" and service.steps == 90
    assert service.latest().result.decision == "delighted"
    assert max(durations) < 0.050


@pytest.mark.slow
def test_demo_flight_with_a_student_publishes_the_state(tmp_path):
    """A simulated demo flight beside confused_short.toml: the blackboard holds student_state and
    student_masses, the telemetry the st_* values, the flight record's events a student_state."""
    from labdrone.executive.mission_record import write_record
    from labdrone.executive.mission_run import fly_mission
    from labdrone.executive.mission_session import MissionSetup

    run = fly_mission(str(DEMO), setup=MissionSetup(student=str(STUDENTS / "confused_short.toml")))
    assert run.result.ok
    mission = run.mission
    feed = mission.student
    assert feed is not None and feed.service.error == ""
    # lockstep: every webcam frame captured during the flight (15 fps from the first tick) was analysed
    assert abs(feed.service.steps - run.result.t_end * 15.0) <= 2
    state = mission.blackboard.get("student_state")
    masses = mission.blackboard.get("student_masses")
    assert state == feed.service.latest().result.decision == "flow"  # the frown starts at 8 s, after landing
    assert sum(masses.values()) == pytest.approx(1.0, abs=1e-9) and "Ω" in masses
    named = mission.named_values
    assert set(ST_NAMES) <= set(named) and all(len(k) <= 10 for k in named)  # NAMED_VALUE_FLOAT names
    assert named["st_state"] == 0.0  # flow, the first state of the frame
    assert sum(named[k] for k in ST_NAMES[:5]) == pytest.approx(1.0)  # pignistic probabilities
    write_record(tmp_path, mission, run.summary)  # what `labdrone run --record` writes for a mission
    events = json.loads((tmp_path / "mission.json").read_text(encoding="utf-8"))["events"]
    student = [e for e in events if e["event"] == "student_state"]
    assert len(student) == 1 and student[0]["state"] == "flow" and student[0]["masses"]["Ω"] < 0.3


ST_NAMES = ("st_flow", "st_bored", "st_frust", "st_conf", "st_delight", "st_omega", "st_state")


@pytest.mark.slow
def test_run_with_a_student_sends_the_state_over_mavlink(tmp_path, capsys):
    """``labdrone run trees/demo.xml --student confused_short.toml --record DIR``: exit 0, and the
    telemetry log holds every st_* NAMED_VALUE_FLOAT and the "Student: flow" STATUSTEXT."""
    mavutil = pytest.importorskip("pymavlink.mavutil")
    assert main(["run", str(DEMO), "--drone", "sim", "--student", str(STUDENTS / "confused_short.toml"),
                 "--record", str(tmp_path), "--quiet"]) == 0
    assert "success: root SUCCESS" in capsys.readouterr().out
    log = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"))
    names, texts = set(), []
    while (msg := log.recv_match(type=["NAMED_VALUE_FLOAT", "STATUSTEXT"])) is not None:
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            names.add(msg.name)
        else:
            texts.append(msg.text)
    log.close()
    assert set(ST_NAMES) <= names
    assert "Student: flow" in texts
