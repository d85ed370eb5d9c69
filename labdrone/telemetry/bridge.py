"""`MavlinkBridge`: the vehicle's one MAVLink service (issue 6).

The executive calls, once per tick and on the tick thread:

- ``publish(snapshot)``: handle what arrived (heartbeats, parameters, commands), resolve pending
  commands against the snapshot, announce stage/failsafe changes by STATUSTEXT, send every stream
  that is due on the executive clock. Never blocks (non-blocking sockets; a reader thread receives).
- ``poll_commands()``: the `GroundCommand` s queued since the last call, for the blackboard.
- ``ground_link_lost(t)``: the ground-link failsafe condition;
- ``take_kill_requests()``: emergency stops / flight terminations received since the last call
  (the executive's kill path, `labdrone.executive.runner.GroundKill`, which cuts the motors
  without waiting for the tree; they are also queued for ``poll_commands``);
- ``set_tree_commands(kinds)``: the command kinds the loaded tree reads, for the policy's
  UNSUPPORTED answers.

Other command sources in the process (the web page, `labdrone.executive.web`) use the same path:
``inject(msg)`` (any thread) hands a pymavlink message to the bridge's input as if it had arrived
on the link -- handled on the tick thread like the rest, recorded in the tlog -- and
``add_ack_listener(f)`` has ``f(command_ack, reason)`` called with every COMMAND_ACK the bridge
sends (on the tick thread; ``reason`` is the refusal or failure text the STATUSTEXT also gives,
"" otherwise).

Commands never act here: see `labdrone.telemetry.commands` for the ACK design. Requests for
messages and stream rates are answered at once (`labdrone.telemetry.ground_requests`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Iterable, Mapping, Protocol

from pymavlink.dialects.v20 import development as mavlink2

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry.commands import (
    CommandPolicy,
    DecodeError,
    GroundCommand,
    KILL_KINDS,
    MavResult,
    SET_MODE_MESSAGE,
    RetryFilter,
    StagePolicy,
    decode_command,
)
from labdrone.telemetry.export import check_estimate, is_finite
from labdrone.telemetry.ground_requests import RequestServer
from labdrone.telemetry.ground_watch import MAV_TYPE_GCS, GroundLinkWatch
from labdrone.telemetry.link import Link, LinkStats, parse_endpoint
from labdrone.telemetry.params import ParameterStore, ParamSpec, ParamType
from labdrone.telemetry.snapshot import DEFAULT_STAGES, LabOrigin, VehicleSnapshot, check_stage_map
from labdrone.telemetry.streams import DEFAULT_RATES_HZ, StreamEncoder, StreamSchedule, check_rates
from labdrone.telemetry.tlog import FlightTime, TlogWriter

__all__ = ["Clock", "BridgeOptions", "MavlinkBridge", "Severity", "BRIDGE_PARAMS", "AckListener"]


BRIDGE_PARAMS = (
    ParamSpec("GCS_TIMEOUT", 5.0, 1.0, 60.0, ParamType.REAL32, "s", "ground heartbeat silence that raises the link failsafe"),
    ParamSpec("CMD_TIMEOUT", 5.0, 0.5, 60.0, ParamType.REAL32, "s", "wait for an IN_PROGRESS command's effect before FAILED"),
)


class Severity:
    """MAV_SEVERITY: 0-3 red in QGC, 4-5 orange, 6-7 normal."""

    EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)


class Clock(Protocol):
    """The executive clock (simulated or monotonic wall time)."""

    def now(self) -> float:
        """Current time (s)."""


AckListener = Callable[[mavlink2.MAVLink_message, str], None]
"""``f(command_ack, reason)``: told of every COMMAND_ACK the bridge sends (`MavlinkBridge.add_ack_listener`)."""


@dataclass(frozen=True)
class BridgeOptions:
    """How the bridge talks.

    Attributes
    ----------
    url : str
        ``udpout:HOST:PORT`` (default: a ground station on this machine), ``udpin:`` or ``tcpin:``.
    allow_remote : bool
        Permit non-loopback endpoints.
    source_system, source_component : int
        Our identity; QGC only creates a vehicle for component 1.
    rates_hz : Mapping[str, float]
        Overrides of `DEFAULT_RATES_HZ` (0 = off).
    max_rate_hz : float
        Fastest stream rate accepted (the executive tick rate: streams go out from ``publish``).
    signing_key : bytes or None
        32-byte MAVLink 2 signing key; unsigned incoming messages are then refused.
    tlog_path : str or None
        Record every message sent and received there.
    origin : LabOrigin
        Geodetic anchor for GLOBAL_POSITION_INT and HOME_POSITION.
    stages : Mapping[int, str]
        The custom_mode map (AVAILABLE_MODES, DO_SET_MODE checks).
    instrument_count : int or None
        Number of instruments in the lab description (bounds MISSION_START/USER_1); None = unchecked.
    ground_timeout_s, command_timeout_s : float
        Defaults of the GCS_TIMEOUT and CMD_TIMEOUT parameters.
    retry_window_s : float
        How long a command is remembered for retry recognition.
    """

    url: str = "udpout:127.0.0.1:14550"
    allow_remote: bool = False
    source_system: int = 1
    source_component: int = 1
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    max_rate_hz: float = 30.0
    signing_key: bytes | None = field(default=None, repr=False)
    tlog_path: str | None = None
    origin: LabOrigin = field(default_factory=LabOrigin)
    stages: Mapping[int, str] = field(default_factory=lambda: dict(DEFAULT_STAGES))
    instrument_count: int | None = None
    ground_timeout_s: float = 5.0
    command_timeout_s: float = 5.0
    retry_window_s: float = 5.0


@dataclass
class _Pending:
    command: GroundCommand
    deadline: float


class MavlinkBridge:
    """Streams the vehicle out, takes ground commands and parameters in.

    Parameters
    ----------
    clock : Clock
        ``clock.now()`` in s; every schedule, timeout and timestamp uses it (the tlog's stamps
        too, as UNIX times anchored when the bridge starts: `FlightTime`), except the signing's.
    options : BridgeOptions
    params : ParameterStore or None
        The tunables to serve; the bridge adds `BRIDGE_PARAMS` if absent and freezes the store.
    policy : CommandPolicy or None
        Whether the mission takes a command now; `StagePolicy` by default.
    wall_time : callable () -> float
        UNIX time for the signing timestamps and the tlog's anchor.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        options: BridgeOptions | None = None,
        params: ParameterStore | None = None,
        policy: CommandPolicy | None = None,
        wall_time: Callable[[], float] = time.time,
    ) -> None:
        options = options if options is not None else BridgeOptions()
        self._clock = clock
        self.options = options
        self._stages = MappingProxyType(check_stage_map(options.stages))
        rates = check_rates({**DEFAULT_RATES_HZ, **options.rates_hz}, max_rate_hz=options.max_rate_hz)
        self._schedule = StreamSchedule(rates)
        self.params = params if params is not None else ParameterStore()
        for spec in BRIDGE_PARAMS:
            if spec.name not in self.params and not self.params.frozen:
                self.params.register(spec)
        for name, value in (("GCS_TIMEOUT", options.ground_timeout_s), ("CMD_TIMEOUT", options.command_timeout_s)):
            if name in self.params:
                result = self.params.set(name, value)
                if not result.accepted:
                    raise ValueError(f"BridgeOptions: {result.reason}")
        self.params.freeze()
        self._policy: CommandPolicy = policy if policy is not None else StagePolicy()
        endpoint = parse_endpoint(options.url, allow_remote=options.allow_remote)
        self._tlog = (TlogWriter(options.tlog_path, wall_time=FlightTime(clock, wall_time=wall_time))
                      if options.tlog_path else None)
        self.link = Link(
            endpoint,
            source_system=options.source_system,
            source_component=options.source_component,
            signing_key=options.signing_key,
            tlog=self._tlog,
            wall_time=wall_time,
        )
        self._boot = clock.now()
        self._encoder = StreamEncoder(self.link.mav, origin=options.origin, boot_time=self._boot, link_quality=self._link_quality)
        self._requests = RequestServer(self.link.mav, schedule=self._schedule, stages=self._stages,
                                       max_rate_hz=options.max_rate_hz, stream_messages=self._stream_messages)
        self._watch = GroundLinkWatch(timeout_s=self._param("GCS_TIMEOUT", options.ground_timeout_s))
        self._retry = RetryFilter(window_s=options.retry_window_s)
        self._queue: list[GroundCommand] = []
        self._kills: list[GroundCommand] = []
        self._pending: dict[int, _Pending] = {}
        self._next_id = 1
        self._snapshot: VehicleSnapshot | None = None
        self._history: deque[StateEstimate] = deque(maxlen=64)
        self._announced_lost = False
        self._refused_reported = 0
        self._refused_report_t = -math.inf
        self._closed = False
        self._in_tick = False  # inside publish/poll_commands: one flush at the end
        self._params_seen = -1
        self._estimate_bad = False
        # messages from other sources in the process (`inject`): deque appends are atomic
        self._injected: deque[mavlink2.MAVLink_message] = deque(maxlen=256)
        self._ack_listeners: list[AckListener] = []

    # -- helpers ----------------------------------------------------------------------------
    def _param(self, name: str, default: float) -> float:
        return self.params.get(name) if name in self.params else default

    def _link_quality(self) -> tuple[int, int]:
        st = self.link.stats()
        bad = st.rx_bad + st.rx_truncated + st.rx_oversized + st.rx_not_mavlink + st.rx_over_budget
        total = bad + st.rx_packets
        return (int(round(10000.0 * bad / total)) if total else 0), bad

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        self.link.send(msg)

    def _ack(self, command: int, result: MavResult, source: tuple[int, int], progress: int = 0,
             reason: str = "") -> None:
        msg = self.link.mav.command_ack_encode(command, int(result), progress, 0, source[0], source[1])
        self._send(msg)
        for listener in list(self._ack_listeners):
            try:
                listener(msg, reason)
            except Exception:  # noqa: BLE001 - a listener's fault must not reach the flight loop
                self._ack_listeners.remove(listener)

    def _prev_estimate(self, cur: StateEstimate, *, min_dt: float = 0.09) -> StateEstimate | None:
        # Differencing over ~0.1 s (three 30 Hz ticks, whose sum may round just below 0.1) keeps
        # the finite-difference roll/pitch rates from being noise.
        for e in reversed(self._history):
            if cur.t - e.t >= min_dt:
                return e
        return None

    # -- public API -------------------------------------------------------------------------
    def inject(self, msg: mavlink2.MAVLink_message) -> None:
        """Hand ``msg`` to the bridge's input as if it had arrived on the link (thread-safe).

        ``msg`` is a packed pymavlink message (its header gives the source system/component the
        ACK goes back to). It is handled on the tick thread at the next ``publish`` or
        ``poll_commands``, by the same code and policy as the link's input, and recorded in the
        tlog. At most 256 wait; beyond that the oldest are dropped.
        """
        self._injected.append(msg)

    def add_ack_listener(self, listener: AckListener) -> None:
        """Call ``listener(command_ack, reason)`` for every COMMAND_ACK sent from now on, on the
        tick thread; one that raises is dropped."""
        self._ack_listeners.append(listener)

    def status_text(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT now (severity 0-7, `Severity`); long texts go out in chunks."""
        if not 0 <= int(severity) <= 7:
            raise ValueError(f"status_text: severity must be in 0..7 (MAV_SEVERITY); got {severity!r}")
        for msg in self._encoder.statustext(int(severity), text):
            self._send(msg)
        if not self._in_tick:
            self.link.flush()

    def publish(self, snapshot: VehicleSnapshot) -> None:
        """One tick of telemetry: handle input, announce changes, send what is due."""
        now = self._clock.now()
        self._in_tick = True
        try:
            self._publish(snapshot, now)
        finally:
            self._in_tick = False
            self.link.flush()

    def _usable(self, snapshot: VehicleSnapshot) -> VehicleSnapshot:
        """The snapshot, with a non-finite estimate dropped (pose streams pause, an ERROR says so).

        A diverged EKF is a flight condition the tree handles, not a reason for telemetry to stop;
        a wrongly shaped estimate is a programming error and raises.
        """
        e = snapshot.estimate
        if e is None:
            return snapshot
        check_estimate(e, where="VehicleSnapshot.estimate", require_finite=False)
        if not is_finite(e):
            if not self._estimate_bad:
                self.status_text(Severity.ERROR, "Estimate not finite: pose streams paused")
            self._estimate_bad = True
            return dataclasses.replace(snapshot, estimate=None)
        if self._estimate_bad:
            self.status_text(Severity.INFO, "Estimate finite again")
        self._estimate_bad = False
        return snapshot

    def _publish(self, snapshot: VehicleSnapshot, now: float) -> None:
        # Most ticks: no input, no change, no pending command, nothing due. Each step looks first
        # whether it has anything to do (the cost of a tick is the code it touches).
        if self.link.has_input or self._injected:
            self._service(now)
        self._announce(self._snapshot, snapshot, now)
        self._snapshot = snapshot
        if self._pending:
            self._resolve_pending(snapshot, now)
        due = self._schedule.due(now)
        if due:
            # Checked when something is due (>= 10 Hz by default), not every tick: it costs.
            snapshot = self._usable(snapshot)
            prev = self._prev_estimate(snapshot.estimate) if snapshot.estimate is not None else None
            intended = self._intended_stage()
            for name in due:
                for msg in self._encoder.encode(name, snapshot, prev=prev, intended=intended):
                    self._send(msg)
            if snapshot.estimate is not None:
                self._history.append(snapshot.estimate)  # finite ones only, for the rate differences

    def _service_pending_input(self) -> None:
        """Handle what has arrived on the link (commands, heartbeats) before a queue is read."""
        if self.link.has_input or self._injected:
            self._in_tick = True
            try:
                self._service(self._clock.now())
            finally:
                self._in_tick = False
                self.link.flush()

    def poll_commands(self) -> list[GroundCommand]:
        """Commands queued since the last call, oldest first (handles pending input first)."""
        self._service_pending_input()
        if not self._queue:
            return []
        out, self._queue = self._queue, []
        return out

    def take_kill_requests(self) -> list[GroundCommand]:
        """Emergency stops / flight terminations queued since the last call, oldest first (handles
        pending input first). Independent of `poll_commands`: each kill command is returned by
        both, once each."""
        self._service_pending_input()
        if not self._kills:
            return []
        out, self._kills = self._kills, []
        return out

    def set_tree_commands(self, kinds: "Iterable[str] | None") -> None:
        """Tell the policy which command kinds the loaded tree reads (None: unknown); a policy
        without ``set_tree_kinds`` ignores it."""
        setter = getattr(self._policy, "set_tree_kinds", None)
        if setter is not None:
            setter(kinds)

    def ground_link_lost(self, t: float) -> bool:
        """True when a ground station was seen and has been silent longer than GCS_TIMEOUT."""
        if self.params.version != self._params_seen:  # a PARAM_SET may have changed it
            self._params_seen = self.params.version
            self._watch.timeout_s = self._param("GCS_TIMEOUT", self._watch.timeout_s)
        return self._watch.lost(t)

    @property
    def ground_station_seen(self) -> bool:
        return self._watch.seen

    def stream_rate(self, name: str) -> float:
        """Current rate (Hz) of a stream."""
        return self._schedule.rate(name)

    def stats(self) -> LinkStats:
        """Link counters (packets, bad/truncated/oversized/unsigned refused)."""
        return self.link.stats()

    def close(self) -> None:
        """Stop the reader thread, close the socket and the tlog (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.link.close()
        if self._tlog is not None:
            self._tlog.close()

    def __enter__(self) -> "MavlinkBridge":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- announcements ----------------------------------------------------------------------
    def _announce(self, old: VehicleSnapshot | None, new: VehicleSnapshot, now: float) -> None:
        # One comparison of what is announced (identical objects compare in C, no __eq__ call);
        # the field by field look only when something differs.
        if old is None or (old.stage, old.home_world, old.failsafe, old.battery_low, old.health) != (
            new.stage, new.home_world, new.failsafe, new.battery_low, new.health
        ):
            self._announce_changes(old, new)
        if self._watch.seen or self._announced_lost:  # never lost before a ground station was seen
            lost = self.ground_link_lost(now)
            if lost and not self._announced_lost:
                self.status_text(Severity.CRITICAL, "Ground link lost")
            elif self._announced_lost and not lost:
                self.status_text(Severity.INFO, "Ground link back")
            self._announced_lost = lost
        refused = self.link.unsigned_refused
        if refused > self._refused_reported and now - self._refused_report_t >= 5.0:
            self.status_text(Severity.WARNING, f"Signing on: refused {refused} unsigned messages")
            self._refused_reported, self._refused_report_t = refused, now

    def _announce_changes(self, old: VehicleSnapshot | None, new: VehicleSnapshot) -> None:
        if old is None or old.stage != new.stage:
            self.status_text(Severity.INFO, f"Stage {new.stage.name} ({new.stage.id})")
            self._send(self._encoder.current_mode(new, self._intended_stage()))
        if old is not None and old.home_world != new.home_world:
            self._send(self._encoder.home_position(new))  # maps move the home marker at once
        if new.failsafe and (old is None or old.failsafe != new.failsafe):
            self.status_text(Severity.CRITICAL, f"Failsafe: {new.failsafe}")
        if new.battery_low and (old is None or not old.battery_low):
            self.status_text(Severity.WARNING, f"Battery low ({new.battery * 100:.0f}%)")
        if old is not None and old.health != new.health:
            for part in ("navdata", "vision"):
                if getattr(old.health, part) and not getattr(new.health, part):
                    self.status_text(Severity.WARNING, f"{part} lost")
                elif not getattr(old.health, part) and getattr(new.health, part):
                    self.status_text(Severity.INFO, f"{part} back")

    def _intended_stage(self) -> int | None:
        for p in self._pending.values():
            if "stage" in p.command.params:
                return int(p.command.params["stage"])
        return None

    def _resolve_pending(self, snapshot: VehicleSnapshot, now: float) -> None:
        for cid, p in list(self._pending.items()):
            if self._policy.effect_seen(p.command, snapshot):
                result = MavResult.ACCEPTED
            elif now >= p.deadline:
                result = MavResult.FAILED
                self.status_text(Severity.WARNING, f"{p.command.kind.value} not carried out (timeout)")
            else:
                continue
            del self._pending[cid]
            self._retry.update_ack(cid, result)
            # progress is only meaningful with IN_PROGRESS (else it is result_param1): 0.
            self._ack(p.command.mav_cmd, result, p.command.source,
                      reason="not carried out (timeout)" if result is MavResult.FAILED else "")

    # -- input ------------------------------------------------------------------------------
    def _service(self, now: float) -> None:
        for msg in self.link.receive():
            self._handle(msg, now)
        injected = self._injected
        while injected:
            msg = injected.popleft()
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf())
            self._handle(msg, now)

    def _for_us(self, msg: mavlink2.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.options.source_system) and tc in (0, self.options.source_component)

    def _handle(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        kind = msg.get_type()
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                if self._watch.heartbeat(source, now):
                    self.status_text(Severity.INFO, f"Ground station {source[0]}:{source[1]} connected")
            return
        if not self._for_us(msg):
            return
        if kind == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._command(source, msg.command, params, msg.confirmation, now)
        elif kind == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            self._command(source, msg.command, params, None, now)
        elif kind == "SET_MODE":  # deprecated, still sent by older ground stations
            params = (float(msg.base_mode), float(msg.custom_mode), 0.0, 0.0, 0.0, 0.0, 0.0)
            self._command(source, SET_MODE_MESSAGE, params, None, now)
        elif kind == "PARAM_REQUEST_LIST":
            for name in self.params:
                self._param_value(name)
        elif kind == "PARAM_REQUEST_READ":
            name = self.params.name_at(msg.param_index) if msg.param_index >= 0 else _param_id(msg.param_id)
            if name is not None and name in self.params:
                self._param_value(name)
        elif kind == "PARAM_SET":
            self._param_set(_param_id(msg.param_id), msg.param_value)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            # A request: mirror ts1, answer with our clock (ns since boot) so the ground can
            # estimate the offset and the link latency.
            self._send(self.link.mav.timesync_encode(int((now - self._boot) * 1e9), msg.ts1))
        elif kind == "MISSION_REQUEST_LIST":
            # No waypoint missions: say so at once so ground stations do not time out.
            self._send(self.link.mav.mission_count_encode(source[0], source[1], 0, msg.mission_type))

    def _param_value(self, name: str) -> None:
        spec = self.params.spec(name)
        self._send(
            self.link.mav.param_value_encode(
                name.encode("ascii"), self.params.get(name), int(spec.type), len(self.params), self.params.index(name)
            )
        )

    def _param_set(self, name: str, value: float) -> None:
        result = self.params.set(name, value)
        if name in self.params:
            self._param_value(name)  # always answer: the new value, or the old one if refused
        if not result.accepted:
            self.status_text(Severity.WARNING, f"PARAM_SET {result.reason}")

    # -- commands ---------------------------------------------------------------------------
    def _command(self, source: tuple[int, int], command: int, params: tuple, confirmation: int | None, now: float) -> None:
        # Requests (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE...) are idempotent: a retry means the
        # answer was lost, so it is served again rather than filtered.
        if self._serve_request(source, command, params) is not None:
            return
        key = RetryFilter.key(source, command, params, confirmation is None)
        original = self._retry.original(key, confirmation, now)
        if original is not None:
            self._retry.remember(key, confirmation, now, original.command_id, original.ack)
            self._ack(command, original.ack, source)
            return
        result, command_id = self._execute(source, command, params, now)
        self._retry.remember(key, confirmation, now, command_id, result)

    def _execute(self, source: tuple[int, int], command: int, params: tuple, now: float) -> tuple[MavResult, int]:
        try:
            decoded = decode_command(command, params, stages=self._stages, instrument_count=self.options.instrument_count)
        except DecodeError as exc:
            self._ack(command, exc.result, source, reason=str(exc))
            self.status_text(Severity.WARNING, f"Command refused: {exc}")
            return exc.result, 0
        if decoded is None:
            self._ack(command, MavResult.UNSUPPORTED, source, reason=f"command {command} is not implemented")
            return MavResult.UNSUPPORTED, 0
        kind, args = decoded
        cmd = GroundCommand(kind, MappingProxyType(args), now, self._next_id, int(command), source)
        verdict = self._policy.verdict(cmd, self._snapshot)
        result = verdict.result
        if result in (MavResult.ACCEPTED, MavResult.IN_PROGRESS):
            self._next_id += 1
            self._queue.append(cmd)
            if kind in KILL_KINDS:
                self._kills.append(cmd)
                self.status_text(Severity.CRITICAL, f"{kind.value}: cutting the motors")
            if result is MavResult.IN_PROGRESS:
                self._pending[cmd.id] = _Pending(cmd, now + self._param("CMD_TIMEOUT", self.options.command_timeout_s))
            self._ack(command, result, source)
            return result, cmd.id
        if result not in (MavResult.DENIED, MavResult.TEMPORARILY_REJECTED, MavResult.UNSUPPORTED):
            raise ValueError("CommandPolicy.verdict: expected ACCEPTED/IN_PROGRESS/DENIED/TEMPORARILY_REJECTED/"
                             f"UNSUPPORTED; got {result!r}")
        self._ack(command, result, source, reason=verdict.reason)
        word = {MavResult.DENIED: "denied", MavResult.UNSUPPORTED: "not supported"}.get(result, "not now")
        self.status_text(Severity.NOTICE, f"{kind.value} {word}: {verdict.reason}")
        return result, 0

    def _serve_request(self, source: tuple[int, int], command: int, params: tuple) -> MavResult | None:
        """Answer a request for messages or rates (`ground_requests`); None if ``command`` is not one."""
        answer = self._requests.serve(command, params)
        if answer is None:
            return None
        result, msgs = answer
        self._ack(command, result, source)
        for m in msgs:
            self._send(m)
        return result

    def _stream_messages(self, name: str) -> list:
        """Stream ``name``'s messages from the newest snapshot (REQUEST_MESSAGE); [] before one."""
        if self._snapshot is None:
            return []
        snapshot = self._usable(self._snapshot)
        prev = self._prev_estimate(snapshot.estimate) if snapshot.estimate is not None else None
        return self._encoder.encode(name, snapshot, prev=prev, intended=self._intended_stage())


def _param_id(raw: object) -> str:
    """A PARAM_* param_id as str (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
