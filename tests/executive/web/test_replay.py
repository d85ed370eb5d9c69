"""A finished flight record replayed: timeline, frames from snapshots or a recorded video, the page."""

from __future__ import annotations

import asyncio
import io
import json
import struct
from pathlib import Path

import aiohttp
import cv2
import numpy as np
import pytest

from labdrone.executive.web.handover import Mailbox
from labdrone.executive.web.replay import RecordError, RecordReplay, ReplayPlayer, serve_record
from labdrone.telemetry import VideoOptions, VideoOut

STAGES = [(0.0, "IDLE"), (1.0, "INITIALISE"), (2.0, "DETECT")]


def make_record(d: Path, *, video: bool = False) -> Path:
    """A small record: 3 s of ticks at 10 Hz, three stages, two tree nodes, two snapshots."""
    d.mkdir(parents=True, exist_ok=True)
    t = np.round(np.arange(0.0, 3.0, 0.1), 3)
    stage = np.array(["IDLE" if x < 1 else "INITIALISE" if x < 2 else "DETECT" for x in t])
    np.savez(d / "mission.npz", t=t, stage=stage, track=np.array(["off"] * len(t)),
             track_method=np.array([""] * len(t)), track_score=np.zeros(len(t)), battery=np.linspace(1, 0.9, len(t)),
             source=np.array(["none"] * len(t)), switch=np.array(["world"] * len(t)), z=t / 3)
    (d / "mission.json").write_text(json.dumps({
        "instrument": "oscilloscope", "stage_log": STAGES, "summary": {"failsafe": ""},
        "events": [{"t": 2.5, "event": "inspect_end", "centred_s": 4.0},
                   {"t": 1.5, "event": "student_state", "state": "flow", "masses": {"flow": 0.7, "Ω": 0.3}}]}))
    (d / "flight_record.jsonl").write_text("\n".join(json.dumps(x) for x in [
        {"t": 0.0, "event": "start"},
        {"t": 0.1, "tick": 1, "path": "/root", "node": "Sequence", "old": "INVALID", "new": "RUNNING"},
        {"t": 0.1, "tick": 1, "path": "/root/leaf", "node": "Leaf", "old": "INVALID", "new": "RUNNING"},
        {"t": 2.0, "tick": 20, "path": "/root/leaf", "node": "Leaf", "old": "RUNNING", "new": "SUCCESS"},
    ]) + "\n")
    (d / "web").mkdir(exist_ok=True)
    (d / "web" / "tree.json").write_text(json.dumps({"paths": ["/root", "/root/leaf"], "node_ids": ["Sequence", "Leaf"]}))
    (d / "web" / "tree.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"><g id="n0" class="bt-node"/></svg>')
    (d / "snapshots").mkdir(exist_ok=True)
    for ts, level in ((0.5, 60), (2.2, 200)):
        cv2.imwrite(str(d / "snapshots" / f"{ts:07.2f}_oscilloscope.png"), np.full((36, 64, 3), level, np.uint8))
    if video:
        out = VideoOut(VideoOptions(path=d / "camera.mp4", fps=10.0, threaded=False, overlay=False), width=64, height=36)
        for k in range(30):  # brightness encodes the frame's time: 0.1 s per frame from t = 0
            out.write(k / 10, np.full((36, 64), 20 + 7 * k, np.uint8), caption="")
        out.close()
    return d


def test_timeline_stages_statuses_events_and_snapshots(tmp_path):
    """The snapshot at a time is the tick's row, the stage log so far, the events seen by then; node
    statuses replay the flight record; frames are the newest snapshot (none before the first)."""
    replay = RecordReplay.load(make_record(tmp_path / "r"))
    assert (replay.t_start, replay.t_end, replay.node_count) == (0.0, 2.9, 2)
    v = replay.view_at(1.55, "RR")
    assert (v.stage, v.t, [s for _, s in v.stage_log]) == ("INITIALISE", 1.5, ["IDLE", "INITIALISE"])
    assert v.student_state == "flow" and v.student_masses == {"flow": 0.7, "Ω": 0.3} and np.isnan(v.centred_s)
    assert replay.view_at(2.6, "").centred_s == 4.0
    assert replay.frame_at(0.4) is None
    assert replay.frame_at(1.0).image.mean() == 60 and replay.frame_at(2.3).image.mean() == 200
    player = ReplayPlayer(replay, Mailbox(), Mailbox())
    player.step(0.5)  # playing from the start: t = 0.5
    assert player.states.take()[-1].statuses == "RR"
    player.seek(2.5)
    player.step(0.0)
    assert player.states.take()[-1].statuses == "RS"
    player.seek(0.0)  # backwards: statuses replayed from the start
    player.control({"action": "pause"})
    player.step(0.0)
    assert player.states.take()[-1].statuses == "II"
    for bad in ({"action": "seek", "t": "later"}, {"action": "speed", "speed": 100}, {"action": "rewind"}):
        with pytest.raises(ValueError, match="replay"):
            player.control(bad)


def test_a_recorded_video_replays_frame_by_frame_at_its_times(tmp_path):
    """With camera.mp4 in the record, the frame shown at t is the one written at t (its brightness,
    20 + 70 t, is the oracle), forwards and after seeking back."""
    replay = RecordReplay.load(make_record(tmp_path / "r", video=True))
    for t in (0.05, 1.23, 2.5, 0.7):
        item = replay.frame_at(t)
        k = int(np.floor(t * 10 + 1e-9))
        assert abs(item.t - k / 10) < 1e-6
        assert abs(item.image.mean() - (20 + 7 * k)) < 4  # H.264 at a low rate: a few levels
    replay.close()


def test_not_a_record_is_refused_with_what_to_do(tmp_path):
    """A directory without mission.npz/json names them and the command that writes them."""
    with pytest.raises(RecordError, match="no mission.npz / mission.json; write one with labdrone run"):
        RecordReplay.load(tmp_path)


def test_the_replay_page_streams_frames_and_state_and_takes_no_commands(tmp_path):
    """serve_record: hello says replay; JPEG frames and states arrive; a command is refused."""
    server = serve_record(make_record(tmp_path / "r"), "127.0.0.1:0", out=io.StringIO(), block=False)

    async def go():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(server.url + "ws") as ws:
                await ws.send_json({"op": "hello", "token": None})
                kinds, frame = set(), None
                while not ({"hello", "state", "replay"} <= kinds and frame is not None):
                    msg = await ws.receive(timeout=10)
                    if msg.type == aiohttp.WSMsgType.BINARY:
                        n = struct.unpack(">I", msg.data[:4])[0]
                        frame = json.loads(msg.data[4:4 + n]), msg.data[4 + n:]
                    else:
                        m = json.loads(msg.data)
                        kinds.add(m["type"])
                        if m["type"] == "hello":
                            assert m["info"]["mode"] == "replay"
                assert frame[0]["camera"] == "snapshot" and frame[1][:2] == b"\xff\xd8"  # a JPEG
                await ws.send_json({"op": "command", "id": 1, "command": "go_home"})
                while True:
                    msg = await ws.receive(timeout=10)
                    m = json.loads(msg.data) if msg.type == aiohttp.WSMsgType.TEXT else {}
                    if m.get("type") == "ack":
                        break
                assert m["result"] == "REFUSED" and "replayed flight" in m["reason"]
    try:
        asyncio.run(go())
    finally:
        server.stop()
