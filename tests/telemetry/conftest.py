"""A pymavlink ground station on loopback and a bridge driven by a fake clock."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is imported (reference/mavlink.md)

import numpy as np
import pytest
from pymavlink import mavutil

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry import (
    BridgeOptions,
    LandedState,
    MavlinkBridge,
    ParameterStore,
    ParamSpec,
    ParamType,
    Stage,
    VehicleSnapshot,
)

TICK_S = 1.0 / 30.0  # the executive's tick


class FakeClock:
    """Executive clock the test advances by hand."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def now(self) -> float:
        return self.t


def make_estimate(t: float, *, x=None, P=None, source: str = "world") -> StateEstimate:
    state = np.zeros(10) if x is None else np.asarray(x, dtype=float)
    cov = np.diag([0.01, 0.01, 0.004, 0.02, 0.02, 0.01, 1e-4, 1e-4, 4e-4, 1e-3]) if P is None else P
    return StateEstimate(t, state, cov, source)


class Harness:
    """Bridge (udpout) -> ground station (udpin on an ephemeral port), one simulated tick at a time."""

    def __init__(
        self, tmp_path, *, params: ParameterStore | None = None, policy=None, gcs_key: bytes | None = None, **options
    ) -> None:
        self.gcs = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", dialect="development", source_system=255, source_component=190
        )
        if gcs_key is not None:
            self.gcs.setup_signing(gcs_key, sign_outgoing=True)
        port = self.gcs.port.getsockname()[1]
        self.clock = FakeClock()
        self.tlog = tmp_path / "session.tlog"
        options.setdefault("tlog_path", str(self.tlog))
        self.bridge = MavlinkBridge(
            self.clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{port}", **options), params=params, policy=policy
        )
        self.received: list = []  # (clock time, message)
        self.stage = Stage(0, "IDLE")
        self.landed = LandedState.ON_GROUND
        self.armed = False
        self.instrument = -1
        self.x = np.zeros(10)
        self.extra: dict = {}

    # -- vehicle side -----------------------------------------------------------------------
    def snapshot(self) -> VehicleSnapshot:
        t = self.clock.now()
        return VehicleSnapshot(
            t=t,
            estimate=make_estimate(t, x=self.x),
            stage=self.stage,
            armed=self.armed,
            landed=self.landed,
            instrument=self.instrument,
            **self.extra,
        )

    def fly(self, stage: Stage) -> None:
        self.stage, self.landed, self.armed = stage, LandedState.IN_AIR, True

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.t += TICK_S
            self.bridge.publish(self.snapshot())
            self.drain()

    # -- ground side ------------------------------------------------------------------------
    def drain(self) -> None:
        while True:
            m = self.gcs.recv_match(blocking=False)
            if m is None:
                return
            if m.get_type() != "BAD_DATA":
                self.received.append((self.clock.now(), m))

    def of_type(self, kind: str) -> list:
        return [m for _, m in self.received if m.get_type() == kind]

    def wait_delivered(self, before: int, *, timeout_s: float = 5.0) -> None:
        """Block until the bridge's reader thread took more than ``before`` packets (loopback delivery)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.rx_count() > before:
                return
            time.sleep(0.001)
        raise AssertionError("the bridge did not receive the ground station's packet within 5 s")

    def rx_count(self) -> int:
        """Every receive event the bridge counted: valid, refused, or broken."""
        st = self.bridge.stats()
        return (st.rx_packets + st.rx_unsigned_refused + st.rx_bad + st.rx_truncated + st.rx_oversized + st.rx_unknown
                + st.rx_not_mavlink + st.rx_over_budget)

    def command(self, command: int, *params: float, confirmation: int = 0, target: int = 1, wait: bool = True) -> list:
        """Send a COMMAND_LONG, let it be handled on the next tick; return the ACKs for it."""
        before = self.rx_count()
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(target, 1, command, confirmation, *p)
        if wait:
            self.wait_delivered(before)
        return self.acks_after_tick(command)

    def acks_after_tick(self, command: int) -> list:
        start = len(self.received)
        self.tick()
        return [m for _, m in self.received[start:] if m.get_type() == "COMMAND_ACK" and m.command == command]

    def heartbeat(self) -> None:
        before = self.rx_count()
        self.gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.wait_delivered(before)

    def texts(self) -> list[str]:
        """STATUSTEXTs as a person reads them: chunks (same non-zero id) joined."""
        out: list[str] = []
        chunks: dict[int, list[str]] = {}
        for m in self.of_type("STATUSTEXT"):
            if m.id == 0:
                out.append(m.text)
                continue
            chunks.setdefault(m.id, []).append(m.text)
            if len(m.text) < 50:
                out.append("".join(chunks.pop(m.id)))
        return out

    def close(self) -> None:
        self.bridge.close()
        self.gcs.close()


@pytest.fixture
def harness(tmp_path):
    """A bridge + ground station pair with default options; closed after the test."""
    made: list[Harness] = []

    def make(**kwargs) -> Harness:
        h = Harness(tmp_path, **kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


@pytest.fixture
def tuning_params() -> ParameterStore:
    """A store with a REAL32 gain and an INT32 count, as other packages would register them."""
    store = ParameterStore()
    store.register(ParamSpec("PID_X_KP", 0.5, 0.0, 2.0, ParamType.REAL32, "1/s", "x position gain"))
    store.register(ParamSpec("INSP_TIME", 10.0, 1.0, 120.0, ParamType.REAL32, "s", "inspection hold time"))
    store.register(ParamSpec("SEARCH_STEPS", 12, 1, 36, ParamType.INT32, "", "yaw sweep steps"))
    return store
