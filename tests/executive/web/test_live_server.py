"""The live page's server against a simulated mission waiting on the pad: bad input, access, load.

One mission (trees of ``trees/student_mission.xml``: the drone waits in IDLE for a start) runs on
a background thread, paced to the wall clock as ``labdrone run --web`` does; every test talks to
its server on loopback and none of them starts the mission.
"""

from __future__ import annotations

import asyncio
import io
import json
import statistics
import threading
import time
from pathlib import Path

import aiohttp
import pytest

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.blackboard import Blackboard
from labdrone.bt.builder import load_tree
from labdrone.executive.mission_session import MissionSetup, mission_entries
from labdrone.executive.runner import Runner
from labdrone.executive.session import open_session
from labdrone.executive.web import attach_web, mint_token

pytestmark = pytest.mark.network

TREE = Path(__file__).resolve().parents[3] / "labdrone" / "trees" / "student_mission.xml"
SECRET = "secret-of-the-live-server-tests"


class Live:
    def __init__(self, url: str, web, tick_times: list[float]) -> None:
        self.url = url
        self.web = web
        self.tick_times = tick_times

    def token(self, who: str, *, ttl_s: float = 600.0, role: str = "student") -> str:
        return mint_token(SECRET.encode(), who, expires_unix=time.time() + ttl_s, role=role)

    def periods(self, t0: float, t1: float) -> list[float]:
        ts = [t for t in list(self.tick_times) if t0 <= t <= t1]
        return [b - a for a, b in zip(ts, ts[1:])]


@pytest.fixture(scope="module")
def live():
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LABDRONE_WEB_SECRET", SECRET)
        session = open_session("sim", mission=MissionSetup(web="127.0.0.1:0"), realtime=True)
        mission = session.services.mission
        mission.blackboard = Blackboard()
        for key, value in mission_entries(mission).items():
            mission.blackboard.set(key, value)
        registry = drone_registry()
        tree = load_tree(str(TREE), registry=registry, services=session.services, blackboard=mission.blackboard)
        web = attach_web("127.0.0.1:0", session=session, tree=tree, registry=registry, out=io.StringIO())
    tick_times: list[float] = []
    session.after_tick.append(lambda t: tick_times.append(time.perf_counter()))
    runner = Runner(tree.root, services=session.services, before_tick=session.before_tick,
                    after_tick=session.after_tick, max_time=900.0)
    thread = threading.Thread(target=runner.run, name="test-runner", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while web.hub.latest_view is None and time.monotonic() < deadline:
        time.sleep(0.05)
    yield Live(web.url, web, tick_times)
    runner.request_stop("tests done")
    thread.join(timeout=30)
    session.close()


async def _hello(session: aiohttp.ClientSession, live: Live, token: str | None):
    ws = await session.ws_connect(live.url + "ws")
    await ws.send_json({"op": "hello", "token": token})
    return ws, await _next(ws, "hello")


async def _next(ws, kind: str, *, timeout: float = 10.0, where=None) -> dict:
    end = time.monotonic() + timeout
    while True:
        msg = await ws.receive(timeout=max(0.01, end - time.monotonic()))
        if msg.type != aiohttp.WSMsgType.TEXT:
            if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                raise AssertionError(f"socket closed while waiting for {kind}")
            continue
        m = json.loads(msg.data)
        if m["type"] == kind and (where is None or where(m)):
            return m


def run(coro):
    return asyncio.run(coro)


def test_page_static_files_and_tree_are_served_with_a_strict_policy(live):
    """/ and /static/* are the page (no inline script allowed), /tree.svg has node ids, /api/info the lab."""
    async def go():
        async with aiohttp.ClientSession() as s:
            async with s.get(live.url) as r:
                assert r.status == 200 and "script-src 'self'" in r.headers["Content-Security-Policy"]
                assert '<script src="/static/app.js"' in await r.text()
            for name in ("app.js", "style.css"):
                async with s.get(live.url + "static/" + name) as r:
                    assert r.status == 200
            async with s.get(live.url + "static/../server.py") as r:
                assert r.status in (403, 404)
            async with s.get(live.url + "tree.svg") as r:
                svg = await r.text()
                assert 'id="n0" class="bt-node"' in svg
            async with s.get(live.url + "api/info") as r:
                info = await r.json()
                assert info["mode"] == "live" and info["instruments"][0] == "oscilloscope"
                assert info["stages"] == ["INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND"]
                assert svg.count('class="bt-node"') == info["node_count"]
            async with s.get(live.url + "api/state") as r:
                state = await r.json()
                assert state["stage"] == "IDLE" and len(state["statuses"]) == info["node_count"]
    run(go())


def test_forged_and_expired_tokens_only_watch_and_their_commands_are_refused(live):
    """A forged or expired token is refused with its reason; the page watches; its commands are REFUSED."""
    forged = live.token("mallory").replace(".student.", ".teacher.")
    expired = live.token("alice", ttl_s=-5)

    async def go():
        async with aiohttp.ClientSession() as s:
            for token, why in ((forged, "signature is not this lab's"), (expired, "expired at")):
                ws, hello = await _hello(s, live, token)
                assert why in hello["token_error"] and hello["access"]["role"] == "watcher"
                await ws.send_json({"op": "command", "id": 1, "command": "emergency_land"})
                ack = await _next(ws, "ack")
                assert (ack["result"], ack["id"]) == ("REFUSED", 1) and "no valid session token" in ack["reason"]
                await ws.close()
                async with s.post(live.url + "api/command", json={"command": "emergency_land"},
                                  headers={"Authorization": f"Bearer {token}"}) as r:
                    body = await r.json()
                    assert r.status == 401 and body["result"] == "REFUSED" and why in body["reason"]
            async with s.post(live.url + "api/command", json={"command": "go_home"}) as r:
                assert r.status == 401 and "no session token" in (await r.json())["reason"]
    run(go())


def test_malformed_messages_and_bodies_are_refused_and_the_page_keeps_working(live):
    """Non-JSON, JSON without an op, a bad id, binary data, a bad POST body: each answered with a
    message, the socket still serving state afterwards."""
    async def go():
        async with aiohttp.ClientSession() as s:
            ws, _ = await _hello(s, live, live.token("alice"))
            for raw, kind, why in (
                    ("{not json", "error", "not JSON"), ('["op"]', "error", "JSON object with an \"op\""),
                    ('{"op": "command", "id": "x", "command": "go_home"}', "error", "id: expected an integer"),
                    ('{"op": "teleport"}', "error", "unknown op 'teleport'"),
                    ('{"op": "command", "id": 3, "command": "go_home", "speed": 9}', "ack", "unexpected key 'speed'")):
                await ws.send_str(raw)
                m = await _next(ws, kind)
                assert why in (m.get("message") or m.get("reason")), m
            await ws.send_bytes(b"\x00\x01")
            assert "JSON text messages only" in (await _next(ws, "error"))["message"]
            assert (await _next(ws, "state"))["stage"] == "IDLE"
            headers = {"Authorization": f"Bearer {live.token('alice')}"}
            async with s.post(live.url + "api/command", data=b"{", headers=headers) as r:
                assert r.status == 400 and "not JSON" in (await r.json())["reason"]
            async with s.post(live.url + "api/command", data=b"x" * 20000, headers=headers) as r:
                assert r.status == 413  # larger than the 16 KiB a command can need
            await ws.close()
    run(go())


def test_an_unknown_instrument_is_refused_and_the_drone_stays_on_the_pad(live):
    """The controller's start with an instrument the lab has not: REFUSED naming the lab's instruments;
    nothing reaches the mission: still IDLE and landed a second later."""
    async def go():
        async with aiohttp.ClientSession() as s:
            ws, hello = await _hello(s, live, live.token("alice"))
            assert hello["access"]["role"] == "controller"
            await ws.send_json({"op": "command", "id": 7, "command": "start", "instrument": "spectrum_analyser",
                                "inspect_s": 10})
            ack = await _next(ws, "ack")
            assert ack["result"] == "REFUSED" and ack["final"]
            assert "no instrument 'spectrum_analyser'; its instruments: oscilloscope" in ack["reason"]
            async with s.post(live.url + "api/command", json={"command": "start", "instrument": "lathe",
                                                              "inspect_s": 10},
                              headers={"Authorization": f"Bearer {live.token('alice')}"}) as r:
                assert r.status == 400 and "no instrument 'lathe'" in (await r.json())["reason"]
            await asyncio.sleep(1.0)
            state = await _next(ws, "state")
            assert state["stage"] == "IDLE" and state["control_state"] == "LANDED" and state["z"] < 0.05
            await ws.close()
    run(go())
    assert live.web.hub.channel.in_flight == 0


def test_a_watcher_is_refused_with_its_place_and_takes_control_when_the_first_leaves(live):
    """Second student: 'place 1', commands refused with that message; the first leaves: in control."""
    async def go():
        async with aiohttp.ClientSession() as s:
            first, h1 = await _hello(s, live, live.token("alice"))
            second, h2 = await _hello(s, live, live.token("bob"))
            assert h1["access"]["role"] == "controller"
            assert h2["access"]["role"] == "waiting" and h2["access"]["place"] == 1
            await second.send_json({"op": "command", "id": 1, "command": "go_home"})
            ack = await _next(second, "ack")
            assert ack["result"] == "REFUSED" and "place 1 in the queue" in ack["reason"]
            await first.close()
            access = await _next(second, "access", where=lambda m: m["role"] == "controller")
            assert access["message"].startswith("You are in control")
            await second.send_json({"op": "command", "id": 2, "command": "go_home"})
            ack = await _next(second, "ack")
            assert (ack["result"], ack["reason"]) == ("DENIED", "on the ground")  # the bridge's own answer
            await second.close()
    run(go())


def test_a_hundred_watchers_are_served_or_refused_without_disturbing_the_tick(live):
    """100 page connections at once: max_watchers (50) get frames, the rest a 'refused' message; the
    tick period under that load stays that of the unloaded run (loose bounds: the machine is shared;
    a server blocking the tick thread would add whole frames of delay)."""
    t_base0 = time.perf_counter()
    time.sleep(3.0)
    t_base1 = time.perf_counter()

    async def viewer(s: aiohttp.ClientSession, results: list) -> None:
        try:
            ws = await s.ws_connect(live.url + "ws")
        except aiohttp.ClientError as exc:
            results.append(("error", str(exc)))
            return
        await ws.send_json({"op": "hello", "token": None})
        frames, refused = 0, ""
        end = time.monotonic() + 6.0
        while time.monotonic() < end:
            try:
                msg = await ws.receive(timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if msg.type == aiohttp.WSMsgType.BINARY:
                frames += 1
            elif msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "refused":
                refused = json.loads(msg.data)["message"]
            elif msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                break
        results.append(("refused", refused) if refused else ("served", frames))
        await ws.close()

    results: list = []
    loads: list[float] = []

    async def go():
        conn = aiohttp.TCPConnector(limit=0)
        async with aiohttp.ClientSession(connector=conn) as s:
            loads.append(time.perf_counter())
            await asyncio.gather(*(viewer(s, results) for _ in range(100)))
            loads.append(time.perf_counter())

    run(go())
    served = [n for kind, n in results if kind == "served"]
    refused = [m for kind, m in results if kind == "refused"]
    assert len(served) == 50 and len(refused) == 50, results
    assert all("at most 50 viewers" in m for m in refused)
    assert min(served) > 30  # every served viewer got frames all along (~30 fps for 6 s)
    base = live.periods(t_base0, t_base1)
    loaded = live.periods(loads[0] + 1.0, loads[1] - 1.0)
    print(f"tick period unloaded median {1e3 * statistics.median(base):.1f} ms max {1e3 * max(base):.1f} ms; "
          f"100 viewers median {1e3 * statistics.median(loaded):.1f} ms max {1e3 * max(loaded):.1f} ms")
    assert abs(statistics.median(loaded) - 1 / 30) < 0.004
    assert sorted(loaded)[int(0.95 * len(loaded))] < 2.0 / 30


def test_the_teachers_emergency_land_always_reaches_the_bridge(live):
    """A teacher's token (not in the queue) sends the emergency land: the bridge answers it (on the
    pad: DENIED 'on the ground'), while a student already controls; other controls are refused."""
    async def go():
        async with aiohttp.ClientSession() as s:
            student, _ = await _hello(s, live, live.token("alice"))
            teacher, hello = await _hello(s, live, live.token("ms-x", role="teacher"))
            assert hello["access"]["role"] == "teacher"
            await teacher.send_json({"op": "command", "id": 1, "command": "emergency_land"})
            ack = await _next(teacher, "ack")
            assert (ack["result"], ack["reason"]) == ("DENIED", "on the ground")
            await teacher.send_json({"op": "command", "id": 2, "command": "go_home"})
            ack = await _next(teacher, "ack", where=lambda m: m["id"] == 2)
            assert ack["result"] == "REFUSED" and "emergency land only" in ack["reason"]
            await teacher.close()
            await student.close()
    run(go())
