"""Shared helpers of the mission tests: lab variants, a loopback ground station, fault injection.

Every flight here is the real stack (simulator, estimator, autopilot, perception, executive); the
only things a test adds are *the world's* faults (a lab file with kicks, a low battery, a moving
instrument) or a sensor that falls silent (`silence_after`), never a shortcut inside the mission.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is imported

import pytest

from labdrone.lab import default_lab_path

TREES = Path(__file__).resolve().parents[2] / "labdrone" / "trees"
MAIN_TREE = str(TREES / "inspect_instrument.xml")
INSPECT_THEN_LAND = str(Path(__file__).with_name("data") / "inspect_then_land.xml")


def lab_variant(directory: Path, extra: str = "", replace: dict[str, str] | None = None) -> str:
    """A copy of the shipped lab description with absolute asset paths, ``replace`` applied
    (regex -> text, each must match) and ``extra`` TOML appended; returns its path."""
    src = default_lab_path()
    text = src.read_text(encoding="utf-8")
    text = text.replace('"assets/', f'"{src.parent / "assets"}/')
    for pattern, new in (replace or {}).items():
        text, n = re.subn(pattern, new, text, flags=re.M)
        assert n >= 1, f"lab_variant: {pattern!r} matched nothing"
    path = Path(directory) / "lab.toml"
    path.write_text(text + "\n" + extra, encoding="utf-8")
    return str(path)


_NOTHING = {"poll_navdata": list, "poll_visual_poses": list, "latest_frame": lambda: None}


def silence_after(t_fault: float, *methods: str):
    """A before-tick hook factory for `fly_mission`: from clock time ``t_fault`` on, the drone's
    ``methods`` (``poll_navdata``, ``poll_visual_poses``, ``latest_frame``) deliver nothing: those
    streams are lost on the way (what was sent is drained and dropped)."""
    def factory(session):
        drone = session.services.drone
        state = {"installed": False}

        def hook(t: float) -> None:
            if t >= t_fault and not state["installed"]:
                for method in methods:
                    original, empty = getattr(drone, method), _NOTHING[method]
                    setattr(drone, method, lambda original=original, empty=empty: (original(), empty())[1])
                state["installed"] = True
        return hook
    return factory


@pytest.fixture(scope="session")
def lab_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("labs")
