"""``labdrone run TREE --web [HOST:]PORT``: the page of a live mission, wired into the run.

`attach_web` is called once the tree is built (the page draws it) and before the runner starts:

- a `FrameTap` joins the mission's frame listeners, a `StateTap` the session's after-tick hooks
  (tick thread; they only copy and hand over);
- a `CommandChannel` on the mission's MAVLink bridge (``attach_mission`` builds the bridge when
  ``MissionSetup.web`` is set, with or without ``--mavlink``);
- the `AccessControl` of the lab's ``[web]`` table, the token secret from it or its environment
  variable -- without one, a secret is drawn for this run and two ready links are printed (a
  student's and the teacher's), enough for a lab operator on this machine;
- the `WebServer` on its own thread, listening on loopback unless the lab's ``[web] host`` opens
  it: ``--web PORT`` listens on the lab's host, ``--web HOST:PORT`` on HOST, which must be a
  loopback address or the lab's own host.

With ``--record DIR`` the drawing and the node paths go to ``DIR/web/tree.svg`` and
``DIR/web/tree.json``, so ``labdrone report DIR --web PORT`` can replay the tree too.
The server stops with the session (`LiveWeb.close`, as a frame listener's ``close``).
"""

from __future__ import annotations

import json
import secrets
import sys
import time
from pathlib import Path
from typing import Any

from labdrone.lab.web import is_loopback

from .access import AccessControl
from .controls import CommandChannel
from .handover import Mailbox
from .server import PageInfo, WebHub, WebServer
from .state import FrameTap, StateTap
from .tokens import mint_token, resolve_secret
from .tree_view import TreeIndex, tree_svg

__all__ = ["WebUnavailable", "parse_web_address", "listen_address", "LiveWeb", "attach_web"]


class WebUnavailable(ValueError):
    """The page cannot be served as asked (bad address, no bridge, port taken)."""


def parse_web_address(text: str) -> tuple[str | None, int]:
    """``[HOST:]PORT`` -> (HOST or None, PORT); PORT 0 picks a free port. ValueError otherwise."""
    host, sep, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"--web {text!r}: expected [HOST:]PORT, e.g. 8080 or 127.0.0.1:8080") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--web {text!r}: port must be in 0..65535; got {port}")
    if sep and not host:
        raise ValueError(f"--web {text!r}: expected [HOST:]PORT; the host is empty")
    return (host or None), port


def listen_address(text: str, web: Any) -> tuple[str, int]:
    """Where to listen for ``--web text`` under the lab's `WebConfig` (see the module docstring)."""
    host, port = parse_web_address(text)
    if host is None:
        return web.host, port
    if not is_loopback(host) and host != web.host:
        raise WebUnavailable(f"--web {text!r}: {host} is not a loopback address; the page listens beyond this "
                             f"machine only where the lab description says so ([web] host, now {web.host!r})")
    return host, port


class LiveWeb:
    """The live page of a run: the taps, the hub and its server (see the module docstring).

    A frame listener of the mission (it forwards to its `FrameTap`), so the session closes it.
    """

    def __init__(self, server: WebServer, frame_tap: FrameTap, state_tap: StateTap, links: list[str]) -> None:
        self.server = server
        self.frame_tap = frame_tap
        self.state_tap = state_tap
        self.links = links

    @property
    def hub(self) -> WebHub:
        return self.server.hub

    @property
    def url(self) -> str:
        return self.server.url

    def __call__(self, frame: Any, view: Any) -> None:
        self.frame_tap(frame, view)

    def close(self) -> None:
        self.server.stop()


def attach_web(address: str, *, session: Any, tree: Any, registry: Any, record: str | None = None,
               out: Any = sys.stdout, unix_time: Any = time.time) -> LiveWeb:
    """Serve the page of this run (see the module docstring); raises `WebUnavailable`.

    ``session`` is the run's `Session` (its mission context, its after-tick hooks), ``tree`` the
    built tree, ``registry`` its node registry (for the drawing's node kinds), ``record`` the
    ``--record`` directory or None, ``out`` where the address goes.
    """
    mission = session.services.mission
    if mission is None:
        raise WebUnavailable("--web needs the mission services (a drone with a lab description: --drone sim or ardrone)")
    bridge = mission.bridge
    if bridge is None:
        raise WebUnavailable("--web needs the MAVLink bridge (attach_mission builds it when MissionSetup.web is set)")
    lab = mission.lab
    try:
        host, port = listen_address(address, lab.web)
    except ValueError as exc:
        raise WebUnavailable(str(exc)) from None
    secret, where = resolve_secret(lab.web)
    links: list[str] = []
    if secret is None:
        secret = secrets.token_bytes(32)
        day = unix_time() + 24 * 3600.0
        links = [f"#token={mint_token(secret, 'operator', expires_unix=day)}",
                 f"#token={mint_token(secret, 'teacher', expires_unix=day, role='teacher')}"]
    index = TreeIndex.of(tree)
    kinds = {decl.node_id: decl.kind for decl in registry}
    try:
        svg: str | None = tree_svg(tree, kinds=kinds)
    except ValueError as exc:
        print(f"warning: the page shows no tree: {exc}", file=sys.stderr)
        svg = None
    frames: Mailbox = Mailbox(size=1)
    states: Mailbox = Mailbox(size=1)
    access = AccessControl(control_timeout_s=lab.web.control_timeout_s, max_connections=lab.web.max_watchers,
                           monotonic=time.monotonic, unix_time=unix_time)
    channel = CommandChannel(bridge, blackboard=lambda: mission.blackboard)
    info = PageInfo(mode="live", lab=lab.name, instruments=tuple(i.name for i in lab.instruments),
                    inspect_s=float(mission.options.inspect_s), node_count=len(index.nodes))
    hub = WebHub(info=info, svg=svg, frames=frames, states=states, access=access, channel=channel, secret=secret,
                 unix_time=unix_time)
    server = WebServer(hub, host=host, port=port)
    try:
        server.start()
    except OSError as exc:
        raise WebUnavailable(f"--web {address}: {exc}") from None
    frame_tap = FrameTap(mission, frames)
    state_tap = StateTap(mission, index.nodes, states)
    live = LiveWeb(server, frame_tap, state_tap, [server.url + link for link in links])
    mission.frame_listeners.append(live)
    session.after_tick.append(state_tap)
    if record:
        d = Path(record) / "web"
        d.mkdir(parents=True, exist_ok=True)
        if svg is not None:
            (d / "tree.svg").write_text(svg, encoding="utf-8")
        (d / "tree.json").write_text(json.dumps({"tree_id": tree.tree_id, **index.as_dict()}) + "\n",
                                     encoding="utf-8")
    print(f"web: {server.url}", file=out, flush=True)
    if links:
        print(f"web: no token secret ({where}); this run's links, valid 24 h:", file=out)
        print(f"web:   student 'operator': {live.links[0]}", file=out)
        print(f"web:   teacher:            {live.links[1]}", file=out, flush=True)
    else:
        print(f"web: tokens checked with {where}", file=out, flush=True)
    return live
