"""The Drone interface: what the executive asks of a drone, simulated or real.

Calls never block for long: commands are queued to the link, sensor data is collected by the
driver (its own threads on the real drone, the stepped simulation in the simulator) and handed
over by the two ``poll``/``latest`` calls, which the tick loop drains once per tick.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .types import CameraId, Command, Frame, NavdataSample

__all__ = ["Drone", "SteppedDrone"]


@runtime_checkable
class Drone(Protocol):
    """A drone the executive can fly.

    All times are on the executive's clock (s). Implementations: ``drone.sim.SimDrone``,
    ``drone.ardrone2.ArDroneClient``, ``drone.stub.StubDrone``.
    """

    @property
    def camera(self) -> CameraId:
        """The camera currently streaming."""
        ...

    def takeoff(self) -> None:
        """Ask for a take-off (AT*REF take-off bit); the drone climbs to about 1 m and hovers."""
        ...

    def land(self) -> None:
        """Ask for a landing (AT*REF land); also the controlled end of any failure."""
        ...

    def emergency(self) -> None:
        """Cut the motors now (AT*REF emergency bit). The drone falls."""
        ...

    def send(self, command: Command) -> None:
        """Set the flight command (AT*PCMD) that the link repeats until the next one."""
        ...

    def select_camera(self, camera: CameraId) -> None:
        """Switch the video stream (``video:video_channel``); frames of the new camera follow."""
        ...

    def poll_navdata(self) -> list[NavdataSample]:
        """Every navdata sample received since the previous call, oldest first."""
        ...

    def latest_frame(self) -> Frame | None:
        """The newest frame received since the previous call, or None if none arrived.

        Older frames that arrived in between are dropped (perception always wants the newest).
        """
        ...

    def close(self) -> None:
        """Stop the link and free its resources. Does not land: call `land` first."""
        ...


@runtime_checkable
class SteppedDrone(Drone, Protocol):
    """A drone whose world advances only when told: the simulator, in lockstep with a
    simulated clock."""

    def step_to(self, t: float) -> None:
        """Advance the simulated world to time ``t`` (s); ``t`` never decreases."""
        ...
