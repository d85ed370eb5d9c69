"""Tests of the lab description loader (labdrone.lab)."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from labdrone.geometry import FRONT_CAMERA_TO_BODY_ROTATION
from labdrone.lab import LabConfigError, default_lab_path, load_lab, parse_lab


def _default_doc() -> dict:
    with default_lab_path().open("rb") as f:
        return tomllib.load(f)


def _dump(doc: dict) -> str:
    """Minimal TOML writer for the test documents (tables, arrays of tables, scalars, arrays)."""
    lines: list[str] = []

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)

    def table(prefix: str, t: dict) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict) and not (
            isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        for k, v in scalars.items():
            lines.append(f"{k} = {value(v)}")
        for k, v in t.items():
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                lines.append(f"[{name}]")
                table(name, v)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for item in v:
                    lines.append(f"[[{name}]]")
                    table(name, item)

    table("", doc)
    return "\n".join(lines) + "\n"


def _write(tmp_path: Path, doc: dict) -> Path:
    """Write ``doc`` beside a copy-free reference to the shipped assets (absolute paths)."""
    assets = default_lab_path().parent
    for key in ("wall_texture", "floor_texture", "ceiling_texture"):
        if isinstance(doc.get("room", {}).get(key), str):
            doc["room"][key] = str(assets / doc["room"][key])
    for inst in doc.get("instruments", []):
        if isinstance(inst.get("template"), str):
            inst["template"] = str(assets / inst["template"])
    if isinstance(doc.get("pad", {}).get("template"), str):
        doc["pad"]["template"] = str(assets / doc["pad"]["template"])
    if isinstance(doc.get("teacher", {}).get("image"), str):
        doc["teacher"]["image"] = str(assets / doc["teacher"]["image"])
    p = tmp_path / "my_lab.toml"
    p.write_text(_dump(doc))
    return p


def test_default_lab_loads_with_reference_camera():
    """The shipped lab loads and its front camera is the AR.Drone 2.0 calibration of the reference."""
    lab = load_lab(default_lab_path())
    f = lab.front_camera
    assert (f.width, f.height, f.rate_hz) == (640, 360, 30.0)
    assert (f.fx, f.fy, f.cx, f.cy) == (569.883, 568.007, 331.403, 135.879)
    assert f.dist_coeffs.shape == (5,)
    b = lab.bottom_camera
    diag_fov = 2 * math.degrees(math.atan(math.hypot(b.width, b.height) / 2 / b.fx))
    assert diag_fov == pytest.approx(64.0, abs=1.0)  # Parrot's 64 deg diagonal lens
    assert [i.kind for i in lab.instruments] == ["oscilloscope", "multimeter", "signal_generator"]
    assert lab.instrument("oscilloscope").template.is_file()


def test_round_trip_writer_reproduces_default():
    """The test's TOML writer is faithful: the default document written out loads identically."""
    doc = _default_doc()
    assert tomllib.loads(_dump(doc)) == doc


def test_front_camera_to_body_is_standard_rotation_and_offset():
    """camera_to_body of the front camera is the frames module's rotation at 0.2 m ahead."""
    t = load_lab(default_lab_path()).front_camera.camera_to_body
    np.testing.assert_allclose(t[:3, :3], FRONT_CAMERA_TO_BODY_ROTATION, atol=1e-12)
    np.testing.assert_allclose(t[:3, 3], [0.2, 0.0, 0.0])


def test_rpy_correction_tilts_the_optical_axis(tmp_path):
    """A 5 deg pitch correction turns the front optical axis 5 deg downwards (positive pitch = nose down)."""
    doc = _default_doc()
    doc["cameras"]["front"]["rpy_correction_deg"] = [0.0, 5.0, 0.0]
    lab = load_lab(_write(tmp_path, doc))
    z_cam_body = lab.front_camera.camera_to_body[:3, 2]
    assert math.degrees(math.atan2(-z_cam_body[2], z_cam_body[0])) == pytest.approx(5.0, abs=1e-9)


def test_instrument_plane_frame_faces_its_viewer():
    """The oscilloscope's plane z axis points into the panel (away from a viewer it faces)."""
    inst = load_lab(default_lab_path()).instrument("oscilloscope")
    pose = inst.plane_to_world()
    normal = np.array([math.cos(math.radians(inst.facing_deg)), math.sin(math.radians(inst.facing_deg)), 0.0])
    np.testing.assert_allclose(pose[:3, 2], -normal, atol=1e-12)
    np.testing.assert_allclose(pose[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # texture v goes down
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)


def test_moving_instrument_interpolates_its_path(tmp_path):
    """An instrument with a path is halfway between keyframes at the mid time, held after the last."""
    doc = _default_doc()
    doc["instruments"][0]["path"] = [
        {"t_s": 10.0, "center_m": [5.0, 0.0, 1.0], "facing_deg": 180.0},
        {"t_s": 30.0, "center_m": [3.0, 2.0, 1.0], "facing_deg": -90.0},
    ]
    inst = load_lab(_write(tmp_path, doc)).instruments[0]
    np.testing.assert_allclose(inst.plane_to_world(20.0)[:3, 3], [4.0, 1.0, 1.0])
    np.testing.assert_allclose(inst.plane_to_world(99.0)[:3, 3], [3.0, 2.0, 1.0])
    # 180 -> -90 is +90 deg the short way: halfway faces 225 deg
    n = -inst.plane_to_world(20.0)[:3, 2]
    assert math.degrees(math.atan2(n[1], n[0])) % 360 == pytest.approx(225.0)


def _refused(tmp_path, doc) -> str:
    with pytest.raises(LabConfigError) as info:
        load_lab(_write(tmp_path, doc))
    return str(info.value)


@pytest.mark.parametrize(
    ("mutate", "key", "expected"),
    [
        (lambda d: d["instruments"][1].__setitem__("width_m", -0.2), "instruments[1].width_m", "a number in"),
        (lambda d: d["instruments"][1].__setitem__("width_m", "wide"), "instruments[1].width_m", "a number"),
        (lambda d: d["instruments"][0].__setitem__("kind", "toaster"), "instruments[0].kind", "one of 'oscilloscope'"),
        (lambda d: d["cameras"]["front"].pop("fx"), "cameras.front.fx", "missing"),
        (lambda d: d["cameras"]["front"].__setitem__("distortion", [0.1, 0.2]), "cameras.front.distortion",
         "an array of 5 numbers"),
        (lambda d: d["cameras"]["bottom"].__setitem__("width", 320.5), "cameras.bottom.width", "an integer"),
        (lambda d: d["room"].__setitem__("x_range_m", [1.0, 6.0]), "room.x_range_m", "min < 0 < max"),
        (lambda d: d["pad"].__setitem__("template", "assets/nope.png"), "pad.template", "an existing file"),
        (lambda d: d["mission"].__setitem__("standoff", 1.5), "mission.standoff", "unknown key"),
        (lambda d: d["failsafe"].__setitem__("battery_land_fraction", 0.3), "failsafe.battery_land_fraction",
         "below battery_return_fraction"),
        (lambda d: d["instruments"][2].__setitem__("name", "oscilloscope"), "instruments[2].name", "unique"),
        (lambda d: d["mavlink"].__setitem__("endpoint", "14550"), "mavlink.endpoint", "connection string"),
        (lambda d: d["sim"]["navdata"].__setitem__("loss", 0.9), "sim.navdata.loss", "in [0.0, 0.5]"),
        (lambda d: d["sim"].__setitem__("kicks", [{"t_s": 3.0, "axis": "w", "delta": 1.0}]), "sim.kicks[0].axis",
         "one of 'x'"),
        (lambda d: d["home"].__setitem__("position_m", [9.0, 0.0]), "home.position_m", "inside the room"),
        (lambda d: d.pop("teacher"), "teacher", "missing"),
        (lambda d: d["instruments"][0].__setitem__("center_m", [7.0, 0.9, 1.05]), "instruments[0].center_m",
         "inside the room"),
        (lambda d: d["instruments"][0].__setitem__("path", [{"t_s": 1.0, "center_m": [1.0, 9.0, 1.0], "facing_deg": 0.0}]),
         "instruments[0].path[0].center_m", "inside the room"),
        (lambda d: d["instruments"][0].__setitem__("path", [{"t_s": 5.0, "center_m": [1.0, 1.0, 1.0], "facing_deg": 0.0},
                                                            {"t_s": 2.0, "center_m": [1.0, 1.0, 1.0], "facing_deg": 0.0}]),
         "instruments[0].path[1].t_s", "times increasing"),
        (lambda d: d["pad"].__setitem__("center_m", [0.4, 0.0, 0.005]), "pad.center_m", "x = y = 0"),
        # centre inside (5.9 < 6.5) but the far edge at 5.9 + 1.4 / 2 = 6.6 is through the wall
        (lambda d: d["benches"][0].__setitem__("size_m", [1.4, 2.6]), "benches[0].size_m", "corner 0 at [6.600"),
        # a yawed bench: 45 deg turns a corner of the 0.8 x 2.6 top to x = 5.9 + 1.2 = 7.1
        (lambda d: d["benches"][0].__setitem__("yaw_deg", 45.0), "benches[0].size_m", "inside the room"),
    ],
)
def test_malformed_lab_is_refused_with_file_key_and_expectation(tmp_path, mutate, key, expected):
    """A malformed lab description raises LabConfigError naming the file, the dotted key and what was expected."""
    doc = _default_doc()
    mutate(doc)
    msg = _refused(tmp_path, doc)
    assert "my_lab.toml" in msg
    assert re.search(rf"(^|\s){re.escape(key)}:", msg), msg
    assert expected in msg, msg


def test_refusal_says_what_came(tmp_path):
    """The message quotes the offending value."""
    doc = _default_doc()
    doc["instruments"][1]["width_m"] = -0.25
    assert "got -0.25" in _refused(tmp_path, doc)


def test_invalid_toml_and_missing_file_are_refused(tmp_path):
    """A syntax error and a missing file are LabConfigErrors naming the file."""
    bad = tmp_path / "broken.toml"
    bad.write_text("name = \n")
    with pytest.raises(LabConfigError, match="broken.toml: not valid TOML"):
        load_lab(bad)
    with pytest.raises(LabConfigError, match="absent.toml: lab description not found"):
        load_lab(tmp_path / "absent.toml")


def test_sim_section_is_optional_and_defaults_apply(tmp_path):
    """Without [sim] the simulator defaults are used (and they differ from the tum_ardrone model)."""
    doc = _default_doc()
    doc.pop("sim")
    lab = parse_lab(tomllib.loads(_write(tmp_path, doc).read_text()), file=tmp_path / "my_lab.toml")
    assert lab.sim.seed == 0
    assert lab.sim.dynamics.tilt_time_constant_s != pytest.approx(1.0 / 7.0, rel=0.05)


def test_shipped_sim_section_writes_out_the_defaults():
    """lab.toml's [sim] values are the SimConfig defaults (its comment says so), the seed aside."""
    from dataclasses import fields, replace

    from labdrone.drone.sim.config import SimConfig

    shipped = load_lab(default_lab_path()).sim
    defaults = SimConfig()
    assert replace(shipped, seed=defaults.seed) == defaults, [
        f.name for f in fields(SimConfig) if getattr(shipped, f.name) != getattr(defaults, f.name)]
    doc = _default_doc()["sim"]
    for section in ("dynamics", "wind", "navdata", "battery", "video", "command", "slam"):
        written = set(doc[section]) - {"outages"}
        declared = {f.name for f in fields(getattr(defaults, section))} - {"outages"}
        assert written == declared, (section, declared ^ written)  # every key written out
