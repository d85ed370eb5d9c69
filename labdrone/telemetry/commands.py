"""Ground commands: decoding COMMAND_LONG/COMMAND_INT, retry recognition, and the acceptance policy.

A command never acts by itself. The bridge decodes it into a `GroundCommand`, asks a
`CommandPolicy` whether the mission can take it now, queues it for ``poll_commands()`` (the
executive writes it into the blackboard, where conditions of the tree read it) and answers with
COMMAND_ACK:

- ``ACCEPTED``: queued, and nothing more to wait for (arm/disarm on the ground, a stage already
  reached...).
- ``IN_PROGRESS`` (progress 0): queued; the final ACK follows when a later snapshot shows the
  effect (`CommandPolicy.effect_seen`, e.g. the stage became GO_HOME) -> ``ACCEPTED``, or after
  ``command_timeout_s`` without it -> ``FAILED`` (nothing acted on it). Emergency stop and flight
  termination are always IN_PROGRESS first, ACCEPTED once a snapshot shows the motors off: the
  executive's kill path (`labdrone.executive.runner.GroundKill`, fed by
  ``MavlinkBridge.take_kill_requests``) cuts them whatever the tree does.
- ``DENIED``: invalid parameters or impossible in this state (LAND while on the ground).
- ``TEMPORARILY_REJECTED``: valid but not now (mission already running, vehicle not ready).
- ``UNSUPPORTED``: a command id we do not implement, or a command nothing in this run carries
  out: the teacher call (USER_2) unless the loaded tree reads it, and, once the executive told the
  policy which command kinds the loaded tree reads (`StagePolicy.set_tree_kinds`, from its
  ``CommandRequested kind=...`` nodes), a return/land request the tree does not read.

Retries (COMMAND_LONG with a higher ``confirmation``, or an identical COMMAND_INT, which has no
confirmation field, within ``retry_window_s``) are answered with the current state of the
original and never queued twice (`RetryFilter`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from types import MappingProxyType
from typing import Iterable, Mapping, Protocol

from labdrone.telemetry.snapshot import LandedState, VehicleSnapshot

__all__ = [
    "MavResult",
    "MavCmd",
    "CommandKind",
    "GroundCommand",
    "Verdict",
    "DecodeError",
    "decode_command",
    "RetryFilter",
    "CommandPolicy",
    "StagePolicy",
    "FORCE_DISARM_MAGIC",
    "SET_MODE_MESSAGE",
    "KILL_KINDS",
    "TREE_KINDS",
]

FORCE_DISARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: disarm even in flight (QGC's emergency stop)
SET_MODE_MESSAGE = 11  # the deprecated SET_MODE message, decoded like DO_SET_MODE; ACKed with command 11


class MavResult(IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class MavCmd(IntEnum):
    """MAV_CMD ids the bridge understands."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    DO_SET_MODE = 176
    DO_FLIGHTTERMINATION = 185
    DO_SET_STANDARD_MODE = 262
    MISSION_START = 300
    COMPONENT_ARM_DISARM = 400
    REQUEST_AUTOPILOT_CAPABILITIES = 520
    GET_MESSAGE_INTERVAL = 510
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    USER_1 = 31010
    USER_2 = 31011


class CommandKind(str, Enum):
    """What the ground asked the mission to do (the blackboard key's value)."""

    MISSION_START = "mission_start"  # params: instrument
    RETURN_HOME = "return_home"
    LAND = "land"
    ARM = "arm"
    DISARM = "disarm"
    EMERGENCY_STOP = "emergency_stop"  # forced disarm: cut the motors now
    FLIGHT_TERMINATION = "flight_termination"
    SET_STAGE = "set_stage"  # params: stage (custom_mode)
    INSPECT_INSTRUMENT = "inspect_instrument"  # params: instrument
    CALL_TEACHER = "call_teacher"
    RELEASE_TEACHER = "release_teacher"


# Cut the motors now: carried out by the executive's kill path, not by the tree.
KILL_KINDS: frozenset[CommandKind] = frozenset({CommandKind.EMERGENCY_STOP, CommandKind.FLIGHT_TERMINATION})
# Carried out only by a tree that reads them (CommandRequested kind=...): with the loaded tree's
# kinds known, one it does not read is UNSUPPORTED. The teacher call is UNSUPPORTED unless known read.
TREE_KINDS: frozenset[CommandKind] = frozenset({CommandKind.RETURN_HOME, CommandKind.LAND,
                                                CommandKind.CALL_TEACHER, CommandKind.RELEASE_TEACHER})
_TEACHER = frozenset({CommandKind.CALL_TEACHER, CommandKind.RELEASE_TEACHER})


@dataclass(frozen=True)
class GroundCommand:
    """A decoded, accepted-for-consideration ground command.

    Attributes
    ----------
    kind : CommandKind
        What to do.
    params : Mapping[str, int]
        Decoded arguments (``instrument``, ``stage``); read-only.
    t : float
        Executive clock time (s) at which the bridge handled it.
    id : int
        Bridge-wide sequence number (1, 2, ...), for logs and for matching the final ACK.
    mav_cmd : int
        The MAV_CMD it came from.
    source : tuple of 2 int
        (system id, component id) of the sender; the ACK goes back to it.
    """

    kind: CommandKind
    params: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    t: float = 0.0
    id: int = 0
    mav_cmd: int = 0
    source: tuple[int, int] = (255, 0)


@dataclass(frozen=True)
class Verdict:
    """A policy's answer: ACCEPTED, IN_PROGRESS, DENIED, TEMPORARILY_REJECTED or UNSUPPORTED, and why."""

    result: MavResult
    reason: str = ""


class DecodeError(ValueError):
    """The command's parameters are invalid: answered with ``result`` (DENIED unless said
    otherwise) and the message in a STATUSTEXT."""

    def __init__(self, message: str, *, result: "MavResult | None" = None) -> None:
        super().__init__(message)
        self.result = MavResult.DENIED if result is None else result


def _whole(value: float, *, where: str, lo: int, hi: int | None) -> int:
    if not math.isfinite(value) or value != round(value):
        raise DecodeError(f"{where}: expected a whole number; got {value}")
    v = int(round(value))
    if v < lo or (hi is not None and v > hi):
        raise DecodeError(f"{where}: expected an integer in [{lo}, {'inf' if hi is None else hi}]; got {v}")
    return v


def decode_command(
    command: int,
    params: tuple[float, ...],
    *,
    stages: Mapping[int, str],
    instrument_count: int | None,
) -> tuple[CommandKind, dict[str, int]] | None:
    """Map a MAV_CMD and its seven parameters onto a mission command.

    Returns None for ids that are not mission commands (the bridge serves the request commands
    itself or answers UNSUPPORTED); raises `DecodeError` (-> DENIED) for bad parameters.

    Parameter conventions (docs/mavlink.md):
    MISSION_START p1 = instrument index; USER_1 p1 = instrument index; USER_2 p1 = 1 call / 0
    release the teacher; DO_SET_MODE p1 = base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1),
    p2 = custom mode = stage id; COMPONENT_ARM_DISARM p1 = 1 arm / 0 disarm, p2 = 21196 force;
    DO_FLIGHTTERMINATION p1 > 0.5 terminates.
    """
    hi_instr = None if instrument_count is None else instrument_count - 1
    p1, p2 = params[0], params[1]
    if command == MavCmd.MISSION_START:
        return CommandKind.MISSION_START, {"instrument": _whole(p1, where="MISSION_START param1 (instrument)", lo=0, hi=hi_instr)}
    if command == MavCmd.USER_1:
        return CommandKind.INSPECT_INSTRUMENT, {"instrument": _whole(p1, where="USER_1 param1 (instrument)", lo=0, hi=hi_instr)}
    if command == MavCmd.USER_2:
        call = _whole(p1, where="USER_2 param1 (1 call / 0 release teacher)", lo=0, hi=1)
        return (CommandKind.CALL_TEACHER if call else CommandKind.RELEASE_TEACHER), {}
    if command == MavCmd.NAV_RETURN_TO_LAUNCH:
        return CommandKind.RETURN_HOME, {}
    if command == MavCmd.NAV_LAND:
        return CommandKind.LAND, {}
    if command == MavCmd.COMPONENT_ARM_DISARM:
        arm = _whole(p1, where="COMPONENT_ARM_DISARM param1 (1 arm / 0 disarm)", lo=0, hi=1)
        if arm:
            return CommandKind.ARM, {}
        forced = math.isfinite(p2) and int(round(p2)) == FORCE_DISARM_MAGIC
        return (CommandKind.EMERGENCY_STOP if forced else CommandKind.DISARM), {}
    if command == MavCmd.DO_FLIGHTTERMINATION:
        if not (math.isfinite(p1) and p1 > 0.5):
            raise DecodeError(f"DO_FLIGHTTERMINATION param1: expected > 0.5 to terminate; got {p1}")
        return CommandKind.FLIGHT_TERMINATION, {}
    if command == MavCmd.DO_SET_STANDARD_MODE:
        standard = _whole(p1, where="DO_SET_STANDARD_MODE param1 (standard mode)", lo=0, hi=255)
        if standard == 5:  # MAV_STANDARD_MODE_SAFE_RECOVERY: return home
            return CommandKind.RETURN_HOME, {}
        if standard == 7:  # MAV_STANDARD_MODE_LAND
            return CommandKind.LAND, {}
        # The standard-modes protocol asks for FAILED when the mode is not supported.
        raise DecodeError(f"standard mode {standard} not supported (5 return, 7 land)", result=MavResult.FAILED)
    if command in (MavCmd.DO_SET_MODE, SET_MODE_MESSAGE):
        base = _whole(p1, where="DO_SET_MODE param1 (base mode)", lo=0, hi=255)
        if not base & 1:
            raise DecodeError(f"DO_SET_MODE: base mode {base} lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1)")
        stage = _whole(p2, where="DO_SET_MODE param2 (custom mode)", lo=0, hi=2**32 - 1)
        if stage not in stages:
            raise DecodeError(f"DO_SET_MODE: custom mode {stage} is not a stage; known: {dict(stages)}")
        return CommandKind.SET_STAGE, {"stage": stage}
    return None


@dataclass
class _Seen:
    confirmation: int
    t: float
    command_id: int
    ack: MavResult


class RetryFilter:
    """Recognises retries of a command already handled, per sender and command id.

    A COMMAND_LONG is a retry when it repeats the parameters of one seen from the same sender less
    than ``window_s`` ago with a *higher* ``confirmation`` (MAVLink command protocol). COMMAND_INT
    has no confirmation: an identical one inside the window is taken as a retry.
    """

    def __init__(self, *, window_s: float = 5.0) -> None:
        if not window_s > 0.0:
            raise ValueError(f"RetryFilter.window_s: expected > 0 s; got {window_s}")
        self._window = window_s
        self._seen: dict[tuple, _Seen] = {}

    @staticmethod
    def key(source: tuple[int, int], command: int, params: tuple[float, ...], is_int: bool) -> tuple:
        # NaN != NaN: key on the repr so "unused" NaN parameters still match.
        return (source, command, is_int, tuple(repr(float(p)) for p in params))

    def original(self, key: tuple, confirmation: int | None, t: float) -> _Seen | None:
        """The record of the original if this is a retry of it, else None (and old records expire)."""
        for k in [k for k, s in self._seen.items() if t - s.t > self._window]:
            del self._seen[k]
        seen = self._seen.get(key)
        if seen is None:
            return None
        if confirmation is None:  # COMMAND_INT
            return seen
        return seen if confirmation > seen.confirmation else None

    def remember(self, key: tuple, confirmation: int | None, t: float, command_id: int, ack: MavResult) -> None:
        """Record a handled command (or a retry, to accept the next higher confirmation)."""
        seen = self._seen.get(key)
        if seen is not None and confirmation is not None and confirmation > seen.confirmation:
            seen.confirmation = confirmation
            return
        self._seen[key] = _Seen(confirmation or 0, t, command_id, ack)

    def update_ack(self, command_id: int, ack: MavResult) -> None:
        """The final ACK of a command that was IN_PROGRESS, so later retries get it."""
        for seen in self._seen.values():
            if seen.command_id == command_id:
                seen.ack = ack


class CommandPolicy(Protocol):
    """What the executive supplies to say whether the mission can take a command now."""

    def verdict(self, command: GroundCommand, snapshot: VehicleSnapshot | None) -> Verdict:
        """ACCEPTED / IN_PROGRESS (queue it) or DENIED / TEMPORARILY_REJECTED / UNSUPPORTED (do not)."""

    def effect_seen(self, command: GroundCommand, snapshot: VehicleSnapshot) -> bool:
        """For an IN_PROGRESS command: does this snapshot show that the tree acted on it?"""


_MISSION_AIR = ("DETECT", "INSPECT", "GO_HOME", "FIND_PAD")
_HOMEWARD = ("GO_HOME", "FIND_PAD", "LAND")
_NO_REQUEST = ("FAILSAFE", "EMERGENCY")


class StagePolicy:
    """The default `CommandPolicy`, written against the stage names of `DEFAULT_STAGES`.

    It reads the snapshot (stage, landed state, battery) and, once told, the command kinds the
    loaded tree reads (`set_tree_kinds`); never the tree itself. An executive with other rules
    passes its own object with the same two methods.

    Parameters
    ----------
    tree_kinds : iterable of CommandKind or str, or None
        Command kinds the loaded tree reads; None: not known (then only the teacher call, which
        no behaviour implements unless a tree reads it, is UNSUPPORTED).
    teacher_present : bool
        A teacher is in the lab (the lab description's ``[teacher] present``); without one a
        teacher call (USER_2 param1 = 1) is DENIED with that reason.
    """

    def __init__(self, *, tree_kinds: "Iterable[CommandKind | str] | None" = None,
                 teacher_present: bool = True) -> None:
        self.teacher_present = bool(teacher_present)
        self.tree_kinds: frozenset[CommandKind] | None = None
        if tree_kinds is not None:
            self.set_tree_kinds(tree_kinds)

    def set_tree_kinds(self, kinds: "Iterable[CommandKind | str] | None") -> None:
        """The command kinds the loaded tree reads (its ``CommandRequested kind=...`` literals);
        None when they cannot be known (a kind bound to a blackboard entry).

        Raises
        ------
        ValueError
            A name that is no `CommandKind` value.
        """
        if kinds is None:
            self.tree_kinds = None
            return
        out = set()
        for kind in kinds:
            try:
                out.add(CommandKind(kind))
            except ValueError:
                known = ", ".join(k.value for k in CommandKind)
                raise ValueError(f"StagePolicy.set_tree_kinds: {kind!r} is no command kind; expected one of {known}") from None
        self.tree_kinds = frozenset(out)

    def _unsupported(self, k: CommandKind) -> str:
        """Why nothing in this run would carry ``k`` out, or ""."""
        if k not in TREE_KINDS:
            return ""
        if self.tree_kinds is None:
            return f"no behaviour handles {k.value}" if k in _TEACHER else ""
        return "" if k in self.tree_kinds else f"the loaded tree does not handle {k.value}"

    def verdict(self, command: GroundCommand, snapshot: VehicleSnapshot | None) -> Verdict:
        k = command.kind
        if k in KILL_KINDS:
            # Safety first: always queued, whatever the state; ACCEPTED once the motors are off.
            return Verdict(MavResult.IN_PROGRESS)
        why = self._unsupported(k)
        if why:
            return Verdict(MavResult.UNSUPPORTED, why)
        if snapshot is None:
            return Verdict(MavResult.TEMPORARILY_REJECTED, "vehicle not ready (no state yet)")
        stage = snapshot.stage.name
        on_ground = snapshot.landed is LandedState.ON_GROUND
        if k is CommandKind.CALL_TEACHER and (stage in _NO_REQUEST or snapshot.failsafe):
            # the failsafe's own return home runs in the GO_HOME.. stages: the snapshot says which
            why = snapshot.failsafe or stage
            return Verdict(MavResult.DENIED, f"failsafe {why}: the failsafe has priority over a teacher call")
        if k is CommandKind.CALL_TEACHER and not self.teacher_present:
            return Verdict(MavResult.DENIED, "no teacher in the lab")
        if stage in _NO_REQUEST and k not in (CommandKind.DISARM, CommandKind.LAND):
            return Verdict(MavResult.DENIED, f"in {stage}")
        if k is CommandKind.ARM:
            return Verdict(MavResult.ACCEPTED) if on_ground else Verdict(MavResult.DENIED, "already flying")
        if k is CommandKind.DISARM:
            if on_ground:
                return Verdict(MavResult.ACCEPTED)
            return Verdict(MavResult.DENIED, "in flight: LAND, or force-disarm (21196) to cut motors")
        if k in (CommandKind.MISSION_START, CommandKind.INSPECT_INSTRUMENT) and stage == "IDLE":
            if not on_ground:
                return Verdict(MavResult.TEMPORARILY_REJECTED, "IDLE but not on the ground")
            if snapshot.battery_low:
                return Verdict(MavResult.DENIED, "battery low")
            return Verdict(MavResult.IN_PROGRESS)
        if k is CommandKind.MISSION_START:
            return Verdict(MavResult.TEMPORARILY_REJECTED, f"mission running ({stage})")
        if k is CommandKind.INSPECT_INSTRUMENT:
            if stage in _MISSION_AIR:
                return Verdict(MavResult.IN_PROGRESS)
            return Verdict(MavResult.TEMPORARILY_REJECTED, f"busy ({stage})")
        if k in (CommandKind.RETURN_HOME, CommandKind.LAND):
            if on_ground:
                return Verdict(MavResult.DENIED, "on the ground")
            if k is CommandKind.RETURN_HOME and stage in _HOMEWARD:
                return Verdict(MavResult.ACCEPTED, f"already {stage}")
            if k is CommandKind.LAND and (stage == "LAND" or snapshot.landed is LandedState.LANDING):
                return Verdict(MavResult.ACCEPTED, "already landing")
            return Verdict(MavResult.IN_PROGRESS)
        if k is CommandKind.CALL_TEACHER:
            if stage == "TEACHER_CALL":
                return Verdict(MavResult.ACCEPTED, "already with the teacher")
            if stage == "IDLE" or stage in _MISSION_AIR:
                if stage == "IDLE" and snapshot.battery_low:
                    return Verdict(MavResult.DENIED, "battery low")
                return Verdict(MavResult.IN_PROGRESS)
            return Verdict(MavResult.TEMPORARILY_REJECTED, f"busy ({stage})")
        if k is CommandKind.RELEASE_TEACHER:
            if stage == "TEACHER_CALL":
                return Verdict(MavResult.IN_PROGRESS)
            return Verdict(MavResult.DENIED, "no teacher call in progress")
        if k is CommandKind.SET_STAGE:
            if command.params["stage"] == snapshot.stage.id:
                return Verdict(MavResult.ACCEPTED, f"already {stage}")
            return Verdict(MavResult.IN_PROGRESS)
        return Verdict(MavResult.DENIED, f"no rule for {k.value}")

    def effect_seen(self, command: GroundCommand, snapshot: VehicleSnapshot) -> bool:
        k = command.kind
        stage = snapshot.stage.name
        if k in KILL_KINDS:
            # motors off: disarmed and not reported flying (navdata: not airborne, or the emergency state)
            return not snapshot.armed and snapshot.landed in (LandedState.ON_GROUND, LandedState.UNDEFINED)
        if k is CommandKind.MISSION_START:
            return stage != "IDLE" and snapshot.instrument == command.params["instrument"]
        if k is CommandKind.INSPECT_INSTRUMENT:
            return stage in ("INITIALISE", "DETECT", "INSPECT") and snapshot.instrument == command.params["instrument"]
        if k is CommandKind.RETURN_HOME:
            return stage in _HOMEWARD
        if k is CommandKind.LAND:
            return stage == "LAND" or snapshot.landed in (LandedState.LANDING, LandedState.ON_GROUND)
        if k is CommandKind.CALL_TEACHER:
            return stage == "TEACHER_CALL"
        if k is CommandKind.RELEASE_TEACHER:
            return stage != "TEACHER_CALL"
        if k is CommandKind.SET_STAGE:
            return snapshot.stage.id == command.params["stage"]
        return True
