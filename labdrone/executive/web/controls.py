"""The page's controls as MAVLink commands, through the bridge's own command path.

A control the page sends (JSON, `parse_command` checks it) becomes a real pymavlink COMMAND_LONG
from the web's own MAVLink identity (system `WEB_SYSTEM`, one component per command in flight),
packed and parsed back as a received frame would be, and handed to
`MavlinkBridge.inject`: the bridge decodes it, asks its command policy and answers with
COMMAND_ACK exactly as for a ground station (``docs/mavlink.md``). `CommandChannel` listens to
the bridge's ACKs (`MavlinkBridge.add_ack_listener`) and gives each command its answers:
``IN_PROGRESS`` then the final ``ACCEPTED``/``FAILED``, or at once ``ACCEPTED``, ``DENIED``,
``TEMPORARILY_REJECTED``, ``UNSUPPORTED``, with the bridge's reason.

=================  ==========================  =========================================
page control       MAV_CMD                     parameters
=================  ==========================  =========================================
start              MISSION_START (300)         p1 instrument index, p2 inspection time (s)
call_teacher       USER_2 (31011)              p1 = 1
release_teacher    USER_2 (31011)              p1 = 0
go_home            NAV_RETURN_TO_LAUNCH (20)
emergency_land     NAV_LAND (21)               (land where it is; the motors are not cut)
=================  ==========================  =========================================

The bridge reads the instrument (p1) of MISSION_START; the inspection time is not one of its
parameters (p2 carries it for the tlog only): when the bridge takes the start (IN_PROGRESS or
ACCEPTED), the channel writes it to the root blackboard entry ``inspect_s`` the inspection leaf
reads when it starts -- on the tick thread, inside the ACK listener, before the tree ticks.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import development as mavlink2

from labdrone.telemetry.commands import MavCmd, MavResult

from .access import EMERGENCY_LAND

__all__ = ["WEB_SYSTEM", "CONTROLS", "CommandError", "WebCommand", "Answer", "parse_command", "CommandChannel"]

WEB_SYSTEM = 250
"""The web page's MAVLink system id (a ground station is usually 255)."""

CONTROLS = ("start", "call_teacher", "release_teacher", "go_home", EMERGENCY_LAND)
INSPECT_S_RANGE = (1.0, 600.0)
_NO_ANSWER_S = 3.0  # the tick loop handles injected commands within a tick or two
_FORGET_S = 60.0  # an IN_PROGRESS command whose final answer never came


class CommandError(ValueError):
    """A control the page sent that is not a command (bad JSON, unknown control or instrument)."""


@dataclass(frozen=True)
class WebCommand:
    """A checked control: its name, the MAV_CMD and seven parameters, the inspection time."""

    control: str
    mav_cmd: int
    params: tuple[float, float, float, float, float, float, float]
    inspect_s: float | None = None
    instrument: str | None = None

    def describe(self) -> str:
        if self.control == "start":
            return f"start: inspect {self.instrument} for {self.inspect_s:g} s"
        return self.control.replace("_", " ")


@dataclass(frozen=True)
class Answer:
    """One answer to a command: the MAV_RESULT name (or ``REFUSED``/``NO_ANSWER`` from the web
    side), the reason, and whether more answers follow (``IN_PROGRESS``)."""

    result: str
    reason: str = ""
    final: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {"result": self.result, "reason": self.reason, "final": self.final}


def _params(*values: float) -> tuple[float, float, float, float, float, float, float]:
    v = [float(x) for x in values] + [0.0] * (7 - len(values))
    return (v[0], v[1], v[2], v[3], v[4], v[5], v[6])


def parse_command(body: object, *, instruments: tuple[str, ...]) -> WebCommand:
    """A checked `WebCommand` from the page's JSON object, or `CommandError` saying what is wrong.

    ``{"command": "start", "instrument": NAME, "inspect_s": S}`` (S in 1..600 s), or
    ``{"command": C}`` for C in call_teacher, release_teacher, go_home, emergency_land. An
    ``id`` key (the page's request number) is allowed beside them; any other key is refused.
    """
    if not isinstance(body, Mapping):
        raise CommandError(f"a command must be a JSON object; got {type(body).__name__}")
    control = body.get("command")
    if control not in CONTROLS:
        raise CommandError(f"command: expected one of {', '.join(CONTROLS)}; got {control!r}")
    allowed = {"command", "id", "op", "token"} | ({"instrument", "inspect_s"} if control == "start" else set())
    extra = sorted(set(body) - allowed)
    if extra:
        raise CommandError(f"{control}: unexpected key {extra[0]!r}; expected {', '.join(sorted(allowed - {'op', 'token'}))}")
    if control == "start":
        name = body.get("instrument")
        if not isinstance(name, str) or name not in instruments:
            raise CommandError(f"start: the lab has no instrument {name!r}; its instruments: {', '.join(instruments)}")
        s = body.get("inspect_s")
        lo, hi = INSPECT_S_RANGE
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not lo <= s <= hi:
            raise CommandError(f"start: inspect_s must be a number of seconds in [{lo:g}, {hi:g}]; got {s!r}")
        return WebCommand("start", int(MavCmd.MISSION_START), _params(instruments.index(name), float(s)),
                          inspect_s=float(s), instrument=name)
    if control in ("call_teacher", "release_teacher"):
        return WebCommand(control, int(MavCmd.USER_2), _params(1.0 if control == "call_teacher" else 0.0))
    if control == "go_home":
        return WebCommand(control, int(MavCmd.NAV_RETURN_TO_LAUNCH), _params())
    return WebCommand(control, int(MavCmd.NAV_LAND), _params())


@dataclass
class _Pending:
    command: WebCommand
    reply: Callable[[Answer], None]
    sent_s: float
    answered: bool = False
    applied: bool = False
    last: str = field(default="")


class CommandChannel:
    """Sends `WebCommand` s into a bridge and routes its COMMAND_ACKs back (module docstring).

    Parameters
    ----------
    bridge : MavlinkBridge
        Its ``inject``, ``add_ack_listener`` and ``options`` (the vehicle's system/component).
    blackboard : callable () -> Blackboard or None
        The root blackboard, read on the tick thread when a start is taken.
    monotonic : callable () -> float
        Seconds, for the answer timeouts.
    """

    def __init__(self, bridge: Any, *, blackboard: Callable[[], Any],
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.bridge = bridge
        self._blackboard = blackboard
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._next = 1
        self._mav = mavlink2.MAVLink(None, srcSystem=WEB_SYSTEM, srcComponent=1)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        bridge.add_ack_listener(self._on_ack)

    @property
    def in_flight(self) -> int:
        with self._lock:
            return len(self._pending)

    def send(self, command: WebCommand, reply: Callable[[Answer], None]) -> None:
        """Inject ``command``; ``reply(answer)`` is called (on the tick thread, or on the caller's
        by `expire`) with each answer. Any thread."""
        opts = self.bridge.options
        with self._lock:
            component = self._free_component()
            if component is None:
                reply(Answer("REFUSED", "too many commands waiting for an answer; try again in a moment"))
                return
            self._pending[component] = _Pending(command, reply, self._monotonic())
            self._mav.srcComponent = component
            p = command.params
            msg = self._mav.command_long_encode(opts.source_system, opts.source_component, command.mav_cmd, 0, *p)
            frame = msg.pack(self._mav)
            received = self._parser.parse_buffer(frame) or []
        if len(received) != 1:  # pragma: no cover - our own frame always parses
            raise RuntimeError(f"CommandChannel: our COMMAND_LONG did not parse back ({received!r})")
        self.bridge.inject(received[0])

    def _free_component(self) -> int | None:
        for _ in range(254):
            c = self._next
            self._next = self._next % 254 + 1
            if c not in self._pending:
                return c
        return None

    def _on_ack(self, ack: Any, reason: str) -> None:
        """The bridge's ACK listener (tick thread)."""
        if ack.target_system != WEB_SYSTEM:
            return
        with self._lock:
            p = self._pending.get(ack.target_component)
            if p is None or p.command.mav_cmd != ack.command:
                return
            result = MavResult(ack.result)
            final = result is not MavResult.IN_PROGRESS
            if final:
                del self._pending[ack.target_component]
            p.answered = True
        if p.command.control == "start" and not p.applied and result in (MavResult.IN_PROGRESS, MavResult.ACCEPTED):
            p.applied = True
            bb = self._blackboard()
            if bb is not None and p.command.inspect_s is not None:
                bb.set("inspect_s", p.command.inspect_s)
        p.reply(Answer(result.name, reason, final))

    def expire(self) -> None:
        """Answer ``NO_ANSWER`` for commands the bridge did not take within 3 s (its tick loop
        stopped); forget IN_PROGRESS ones whose final answer never came (call periodically)."""
        now = self._monotonic()
        late: list[_Pending] = []
        with self._lock:
            for c, p in list(self._pending.items()):
                if (not p.answered and now - p.sent_s > _NO_ANSWER_S) or now - p.sent_s > _FORGET_S:
                    del self._pending[c]
                    late.append(p)
        for p in late:
            if not p.answered:
                p.reply(Answer("NO_ANSWER", f"the executive did not answer within {_NO_ANSWER_S:.0f} s "
                                            "(is the mission still running?)"))
