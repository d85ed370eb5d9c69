"""The camera video of a run -- what the student watches -- from the mission's frames.

`labdrone run --video TARGET` (repeatable) streams and/or records the drone's camera:
``udp://HOST:PORT`` (MPEG-TS), ``rtp://HOST:PORT`` (RTP H.264, QGroundControl's "UDP h.264 Video
Stream", port 5600) or a file path (``.mp4``, ``.mkv``, ``.ts``). `VideoFeed` is a frame
listener of the `MissionContext`: it receives every camera frame the run takes from the drone
(one per tick at most, the newest) with the tracker's answer on it, and hands both to a
`labdrone.telemetry.VideoOut` (the outline and a caption "STAGE target" drawn on the picture).
"""

from __future__ import annotations

import os
from typing import Any

from labdrone.drone.types import Frame
from labdrone.telemetry import VideoOptions, VideoOut
from labdrone.telemetry.video import STREAM_SCHEMES

__all__ = ["video_options", "VideoFeed"]


def video_options(targets: list[str], *, simulated: bool) -> VideoOptions | None:
    """`VideoOptions` from the ``--video`` targets (at most one stream URL and one recording
    path); None for no target. A simulated run encodes inside the tick (``threaded=False``): it
    runs faster than real time, and a worker thread would drop frames it could not keep up with.

    Raises ValueError naming the target when there are two streams or two recordings.
    """
    url = path = None
    for target in targets:
        scheme = target.split("://", 1)[0].lower() if "://" in target else ""
        if scheme:
            if scheme not in STREAM_SCHEMES:
                raise ValueError(f"--video {target!r}: expected {' or '.join(s + '://HOST:PORT' for s in STREAM_SCHEMES)}"
                                 " or a recording path (.mp4, .mkv, .ts)")
            if url is not None:
                raise ValueError(f"--video {target!r}: one live stream per run ({url!r} already given)")
            url = target
        else:
            if path is not None:
                raise ValueError(f"--video {target!r}: one recording per run ({path!r} already given)")
            path = os.fspath(target)
    if url is None and path is None:
        return None
    return VideoOptions(url=url, path=path, threaded=not simulated)


class VideoFeed:
    """A `MissionContext` frame listener writing to ``video`` (see the module docstring).

    Parameters
    ----------
    video : VideoOut
        Open video output; `close` closes it.
    mission : MissionContext
        For the caption (stage, the tracked target).
    """

    def __init__(self, video: VideoOut, mission: Any) -> None:
        self.video = video
        self.mission = mission

    def __call__(self, frame: Frame, view: Any) -> None:
        """One camera frame, and the tracker's answer on it (None when no tracker ran on it)."""
        found = view is not None and view.result.found
        caption = self.mission.stage if view is None else f"{self.mission.stage}  {view.target}"
        self.video.write(frame.t_capture, frame.image, corners=view.result.corners_px if found else None,
                         caption=caption)

    def close(self) -> None:
        self.video.close()
