"""The web page of a mission: the student watches the camera, the stages and the tree, and commands.

- `live.attach_web`: ``labdrone run TREE --web [HOST:]PORT`` (the live page, wired into the run);
- `replay.serve_record`: ``labdrone report RECORD --web [HOST:]PORT`` (a finished flight replayed);
- `tokens.mint_token` / `tokens.verify_token`: the lab server's session tokens (HMAC-SHA256);
- `access.AccessControl`: one student in control, first come first served (thesis §1.4.4);
- `controls`: the page's controls as MAVLink COMMAND_LONG through the bridge's command path;
- `state`: the tick-thread taps (frames, mission snapshots) and `handover.Mailbox`;
- `server`: the aiohttp server on its own thread; `static/`: the page (HTML, CSS, JavaScript).
"""

from __future__ import annotations

from .access import AccessControl, AccessFull, AccessView
from .controls import CommandChannel, CommandError, WebCommand, parse_command
from .handover import Mailbox
from .live import LiveWeb, WebUnavailable, attach_web, parse_web_address
from .replay import RecordError, RecordReplay, serve_record
from .server import PageInfo, WebHub, WebServer
from .state import SIX_STAGES, FrameTap, MissionView, StateTap
from .tokens import Principal, TokenError, mint_token, resolve_secret, verify_token
from .tree_view import TreeIndex, tree_svg

__all__ = [
    "AccessControl", "AccessFull", "AccessView",
    "CommandChannel", "CommandError", "WebCommand", "parse_command",
    "Mailbox",
    "LiveWeb", "WebUnavailable", "attach_web", "parse_web_address",
    "RecordError", "RecordReplay", "serve_record",
    "PageInfo", "WebHub", "WebServer",
    "SIX_STAGES", "FrameTap", "MissionView", "StateTap",
    "Principal", "TokenError", "mint_token", "resolve_secret", "verify_token",
    "TreeIndex", "tree_svg",
]
