"""The ``[student]`` and ``[affect]`` sections of the lab description."""

from __future__ import annotations

import tomllib

import pytest

from labdrone.lab import AffectConfig, LabConfigError, StudentConfig, default_lab_path, parse_lab


def _doc() -> dict:
    with default_lab_path().open("rb") as f:
        return tomllib.load(f)


def _parse(doc: dict):
    return parse_lab(doc, file=default_lab_path())


def test_shipped_lab_writes_out_the_defaults():
    """The shipped lab's [affect] block is the dataclass defaults; its webcam is 640x480, f 600 px."""
    lab = _parse(_doc())
    assert lab.affect == AffectConfig()
    assert lab.student.webcam.K[0, 0] == 600.0 and (lab.student.webcam.width, lab.student.webcam.height) == (640, 480)


def test_sections_are_optional():
    """Without [student] and [affect] the defaults apply."""
    doc = _doc()
    del doc["student"], doc["affect"]
    lab = _parse(doc)
    assert lab.student == StudentConfig() and lab.affect == AffectConfig()


@pytest.mark.parametrize("section, key, value, expected", [
    ("student", "neutral_s", "3", "student.neutral_s: expected a number in [0.5, 60.0]"),
    ("student.webcam", "fx", -1.0, "student.webcam.fx: expected a number >= 1.0"),
    ("student.webcam", "lens", "wide", "student.webcam.lens: unknown key"),
    ("affect", "window_s", "ten", "affect.window_s: expected a number"),
    ("affect", "fusion", "average", "affect.fusion: expected one of"),
])
def test_bad_values_name_the_key(section, key, value, expected):
    """A wrong type, a bound or a typo is refused with the file and the dotted key."""
    doc = _doc()
    table = doc
    for part in section.split("."):
        table = table[part]
    table[key] = value
    with pytest.raises(LabConfigError) as err:
        _parse(doc)
    assert expected in str(err.value) and "lab.toml" in str(err.value)


def test_events_path_is_relative_to_the_lab_file():
    """``events`` resolves against the lab file's folder (the file may not exist yet)."""
    doc = _doc()
    doc["student"]["events"] = "session/events.jsonl"
    lab = _parse(doc)
    assert lab.student.events == (default_lab_path().parent / "session" / "events.jsonl").resolve()
