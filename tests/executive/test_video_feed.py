"""`labdrone run --video`: the targets parsed, and the mission's frames reaching a recording."""

from __future__ import annotations

import av
import numpy as np
import pytest

from labdrone.behaviours import NavdataCache
from labdrone.drone.stub import StubDrone
from labdrone.drone.types import CameraId, Frame
from labdrone.executive.clock import SimClock
from labdrone.executive.mission import MissionContext, MissionOptions
from labdrone.executive.video_feed import VideoFeed, video_options
from labdrone.lab import default_lab_path, load_lab
from labdrone.telemetry import VideoOut


def test_targets_parse_into_one_stream_and_one_recording(tmp_path):
    """A stream URL and a recording path make one VideoOptions (threaded only for a real drone);
    a second stream, a second recording or another scheme are refused, naming the target."""
    opts = video_options(["rtp://127.0.0.1:5600", str(tmp_path / "cam.mp4")], simulated=True)
    assert opts.url == "rtp://127.0.0.1:5600" and opts.path == str(tmp_path / "cam.mp4") and not opts.threaded
    assert video_options(["udp://127.0.0.1:5600"], simulated=False).threaded
    assert video_options([], simulated=True) is None
    with pytest.raises(ValueError, match="one live stream per run"):
        video_options(["udp://127.0.0.1:1", "rtp://127.0.0.1:2"], simulated=True)
    with pytest.raises(ValueError, match="one recording per run"):
        video_options(["a.mp4", "b.mkv"], simulated=True)
    with pytest.raises(ValueError, match=r"'http://x': expected udp://HOST:PORT or rtp://HOST:PORT"):
        video_options(["http://x"], simulated=True)


def test_every_frame_taken_from_the_drone_is_recorded(tmp_path):
    """With a listener registered the mission takes each new frame even when no tracker runs:
    30 frames at 30 fps from the stub drone give a 30-frame recording of the camera's size."""
    lab = load_lab(default_lab_path())
    cam = lab.front_camera
    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, (cam.height, cam.width), dtype=np.uint8)
    frames = [Frame(t_capture=k / 30.0, t_received=k / 30.0 + 0.01, camera=CameraId.FRONT, seq=k, image=image)
              for k in range(30)]
    drone = StubDrone(frames=frames)
    ctx = MissionContext(lab=lab, drone=drone, clock=SimClock(), navdata=NavdataCache(),
                         options=MissionOptions(instrument=lab.instruments[0].name, inspect_s=5.0))
    path = tmp_path / "camera.mp4"
    feed = VideoFeed(VideoOut(video_options([str(path)], simulated=True), width=cam.width, height=cam.height), ctx)
    ctx.frame_listeners.append(feed)
    for k in range(30):
        t = k / 30.0 + 0.02
        drone.step_to(t)
        ctx.before_tick(t)
    feed.close()
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        decoded = list(container.decode(stream))
    assert len(decoded) == 30 and (stream.width, stream.height) == (cam.width, cam.height)
    assert feed.video.counts.written == 30 and feed.video.counts.dropped == 0


def test_a_failing_listener_is_dropped_and_noted():
    """A listener that raises is removed and the failure is an event of the record; the tick goes on."""
    lab = load_lab(default_lab_path())
    image = np.zeros((lab.front_camera.height, lab.front_camera.width), np.uint8)
    drone = StubDrone(frames=[Frame(t_capture=0.0, t_received=0.01, camera=CameraId.FRONT, seq=0, image=image)])
    ctx = MissionContext(lab=lab, drone=drone, clock=SimClock(), navdata=NavdataCache(),
                         options=MissionOptions(instrument=lab.instruments[0].name, inspect_s=5.0))

    def broken(frame, view):
        raise RuntimeError("encoder gone")
    ctx.frame_listeners.append(broken)
    drone.step_to(0.05)
    ctx.before_tick(0.05)
    assert ctx.frame_listeners == []
    assert ctx.log.events[-1][1:] == ("frame_listener_failed", {"listener": "function",
                                                                 "error": "RuntimeError: encoder gone"})
