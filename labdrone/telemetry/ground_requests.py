"""`RequestServer`: the ground's requests the bridge answers itself, without the mission.

A ground station asks for messages and stream rates with MAV_CMD commands (MAVLink command
protocol): SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL change or read the rate of one of the
bridge's streams (`labdrone.telemetry.streams`); REQUEST_MESSAGE asks for one message now: a
stream's message from the newest snapshot, AUTOPILOT_VERSION (capabilities, software version)
or AVAILABLE_MODES (the stages, one message each or all); the deprecated
REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION are REQUEST_MESSAGE of AUTOPILOT_VERSION
and HOME_POSITION. A request is idempotent, so `MavlinkBridge` serves a retried one again
instead of filtering it as a retry, and it never reaches the `CommandPolicy`.

`RequestServer.serve` answers a request with the COMMAND_ACK result and the messages to send
after the ACK; the bridge sends both (the ACK first, as the protocol wants).
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

from pymavlink.dialects.v20 import development as mavlink2

from labdrone import __version__
from labdrone.telemetry.commands import MavCmd, MavResult
from labdrone.telemetry.snapshot import STANDARD_MODES
from labdrone.telemetry.streams import DEFAULT_RATES_HZ, MSG, StreamSchedule

__all__ = ["RequestServer", "GET_HOME_POSITION"]

M = mavlink2
_MSG_NAME = {v: k for k, v in MSG.items()}
GET_HOME_POSITION = 410
"""MAV_CMD_GET_HOME_POSITION (deprecated; REQUEST_MESSAGE of HOME_POSITION)."""

_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)
_NOT_SELECTABLE = ("FAILSAFE", "EMERGENCY")

Answer = tuple[MavResult, list[mavlink2.MAVLink_message]]
"""The COMMAND_ACK result of a request and the messages that follow the ACK."""


class RequestServer:
    """Answers MAVLink requests for messages and stream rates.

    Parameters
    ----------
    mav : pymavlink MAVLink
        The link's encoder (its system and component ids go in every message).
    schedule : StreamSchedule
        The bridge's stream rates, changed by SET_MESSAGE_INTERVAL.
    stages : Mapping[int, str]
        custom_mode -> stage name, for AVAILABLE_MODES.
    max_rate_hz : float
        Fastest stream rate a SET_MESSAGE_INTERVAL may ask (the tick rate).
    stream_messages : callable (name) -> list
        The messages of stream ``name`` from the newest snapshot; ``[]`` before the first one.
    """

    def __init__(self, mav: mavlink2.MAVLink, *, schedule: StreamSchedule, stages: Mapping[int, str],
                 max_rate_hz: float, stream_messages: Callable[[str], list]) -> None:
        self._mav = mav
        self._schedule = schedule
        self._stages = stages
        self._max_rate_hz = max_rate_hz
        self._stream_messages = stream_messages

    def serve(self, command: int, params: tuple) -> Answer | None:
        """The answer to ``command`` (MAV_CMD id, its seven params); None if it is not a request."""
        if command == MavCmd.SET_MESSAGE_INTERVAL:
            return self._set_interval(params), []
        if command == MavCmd.GET_MESSAGE_INTERVAL:
            msg_id = int(params[0]) if math.isfinite(params[0]) else -1
            name = _MSG_NAME.get(msg_id)
            rate = self._schedule.rate(name) if name is not None else 0.0
            # MESSAGE_INTERVAL: -1 = not streamed (off, or not a stream of ours).
            interval = self._mav.message_interval_encode(max(0, msg_id), int(round(1e6 / rate)) if rate > 0 else -1)
            return MavResult.ACCEPTED, [interval]
        if command == MavCmd.REQUEST_MESSAGE:
            msgs = self._requested(int(params[0]) if math.isfinite(params[0]) else -1, params[1])
            if msgs is None:
                return MavResult.UNSUPPORTED, []
            if not msgs:
                return MavResult.TEMPORARILY_REJECTED, []
            return MavResult.ACCEPTED, msgs
        if command in (MavCmd.REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION):
            msg_id = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION if command != GET_HOME_POSITION else M.MAVLINK_MSG_ID_HOME_POSITION
            msgs = self._requested(msg_id, 0.0) or []
            return (MavResult.ACCEPTED if msgs else MavResult.TEMPORARILY_REJECTED), msgs
        return None

    def _set_interval(self, params: tuple) -> MavResult:
        name = _MSG_NAME.get(int(params[0])) if math.isfinite(params[0]) else None
        interval_us = params[1]
        if name is None or not math.isfinite(interval_us):
            return MavResult.DENIED
        if interval_us == -1:
            self._schedule.set_rate(name, 0.0)
        elif interval_us == 0:
            self._schedule.set_rate(name, DEFAULT_RATES_HZ[name])
        elif interval_us > 0 and 1e6 / interval_us <= self._max_rate_hz:
            self._schedule.set_rate(name, 1e6 / interval_us)
        else:
            return MavResult.DENIED
        return MavResult.ACCEPTED

    def _requested(self, msg_id: int, param2: float) -> list | None:
        """Messages for REQUEST_MESSAGE (None = we cannot produce that message; [] = not yet)."""
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self._autopilot_version()]
        if msg_id == M.MAVLINK_MSG_ID_AVAILABLE_MODES:
            return self._available_modes(int(param2) if math.isfinite(param2) else 0)
        name = _MSG_NAME.get(msg_id)
        if name is None:
            return None
        return self._stream_messages(name)

    def _autopilot_version(self) -> mavlink2.MAVLink_message:
        parts = [int(p) if p.isdigit() else 0 for p in (__version__.split(".") + ["0", "0"])[:3]]
        sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | M.FIRMWARE_VERSION_TYPE_DEV
        return self._mav.autopilot_version_encode(_CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)

    def _available_modes(self, index: int) -> list | None:
        modes = sorted(self._stages.items())
        if index < 0 or index > len(modes):
            return None
        chosen = range(1, len(modes) + 1) if index == 0 else [index]
        out = []
        for i in chosen:
            mode, name = modes[i - 1]
            props = M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE if name in _NOT_SELECTABLE else 0
            standard = STANDARD_MODES.get(name, M.MAV_STANDARD_MODE_NON_STANDARD)
            out.append(self._mav.available_modes_encode(len(modes), i, standard, mode, props, name.encode("ascii")))
        return out
