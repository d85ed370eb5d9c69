"""Where the AR.Drone 2.0 is and how its link behaves: `ArDroneLink`, and the link's counters `LinkStats`.

`ArDroneLink` holds the address, the ports (the drone's 5554 navdata, 5555 video, 5556 AT, or a
shifted layout for the emulator), the modelled delays and the link's timings; it checks them when
built, so a bad option fails before any socket opens. `ArDroneLink.from_environment` reads
``LABDRONE_ARDRONE_HOST`` and ``LABDRONE_ARDRONE_PORT_BASE``; `check_host` and `resolve_host` are
what ``labdrone run|check --drone ardrone:HOST`` checks the host with. `ArDroneClient`
(client.py) flies on a link and counts what it drops in `LinkStats`.
"""

from __future__ import annotations

import ipaddress
import math
import os
import re
import socket
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from labdrone.lab import LabConfig

__all__ = ["ArDroneLink", "LinkStats", "DEFAULT_NAVDATA_DELAY_S", "DEFAULT_VIDEO_DELAY_S", "check_host",
           "resolve_host"]

DEFAULT_NAVDATA_DELAY_S = 0.040  # tum_ardrone's defaults (reference/tum-ardrone.md)
DEFAULT_VIDEO_DELAY_S = 0.075
_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?")


def check_host(host: object) -> str:
    """``host`` if it is an IPv4 address or a host name (RFC 1123 labels); else ``ValueError``
    saying what was expected. IPv6 is refused: the client's sockets are IPv4, as the drone's
    Wi-Fi is."""
    if not isinstance(host, str) or not host:
        raise ValueError(f"expected an IPv4 address or a host name; got {host!r}")
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        address = None
    if address is not None:
        if address.version != 4:
            raise ValueError(f"expected an IPv4 address (the drone's link is IPv4); got {host!r}")
        return host
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    if len(host) > 253 or not all(_LABEL.fullmatch(label) for label in labels):
        raise ValueError(f"expected an IPv4 address or a host name (letters, digits, '-' and '.'); got {host!r}")
    if labels[-1].isdigit():
        raise ValueError(f"expected an IPv4 address (four numbers 0..255) or a host name; got {host!r}")
    return host


def resolve_host(host: str) -> str:
    """The IPv4 address of ``host`` (itself if it is one); ``ValueError`` naming the host when it
    does not resolve."""
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        detail = getattr(exc, "strerror", None) or str(exc)
        raise ValueError(f"cannot resolve host {host!r} ({detail}); give the drone's IPv4 address "
                         f"(192.168.1.1 on its own Wi-Fi)") from None
    return str(infos[0][4][0])


def _check_port(name: str, value: object, *, lo: int) -> None:
    if not (isinstance(value, int) and lo <= value <= 65535):
        raise ValueError(f"ArDroneLink.{name} must be an integer port in {lo}..65535; got {value!r}")


def _check_positive(name: str, value: object) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"ArDroneLink.{name} must be a finite number > 0 (s); got {value!r}")


@dataclass(frozen=True)
class ArDroneLink:
    """Where the drone is and how the link behaves.

    Attributes
    ----------
    host : str
        Drone address.
    at_port, navdata_port, video_port : int
        UDP AT, UDP navdata, TCP video ports on the drone.
    local_navdata_port : int or None
        Local UDP port the navdata arrives on. None: the drone's navdata port (5554, as ARDroneLib
        binds) for a remote drone, any free port on loopback (the emulator answers to the sender);
        0: any free port. If the port is taken, any free one is used and `LinkStats.last_error` says so.
    navdata_delay_s, video_delay_s : float or None
        Modelled delay from capture to arrival (s); None: the lab's ``[sim]`` values, else defaults.
    navdata_demo : bool
        False (default): full navdata (~200 Hz) with the demo, time and phys-measures options, what
        tum_ardrone flies on (ardrone_autonomy's ``navdata_demo`` 0); True: demo navdata (~15 Hz),
        enough to watch the drone (``labdrone check``). Over the emulator the inspection hold's
        median error from the ground truth was 1.4 cm on demo navdata and 0.9 cm on full navdata
        (the direct simulator's 0.8-0.9 cm): the EKF's velocity, which the D terms act on, is
        measured 200 times a second instead of 15.
    at_period_s : float
        AT packet period (s).
    navdata_timeout_s : float
        Silence after which the start packet is sent again (s).
    ack_timeout_s : float
        Wait for the command-ACK bit to set, then to clear (s).
    config_retries : int
        Re-sends of a CONFIG that got no ACK.
    video : bool
        Connect the video stream.
    color : bool
        BGR frames instead of grayscale.
    connect_timeout_s : float
        TCP connect timeout of the video stream (s).
    """

    host: str = "192.168.1.1"
    at_port: int = 5556
    navdata_port: int = 5554
    video_port: int = 5555
    local_navdata_port: int | None = None
    navdata_delay_s: float | None = None
    video_delay_s: float | None = None
    navdata_demo: bool = False
    at_period_s: float = 0.03
    navdata_timeout_s: float = 1.0
    ack_timeout_s: float = 0.5
    config_retries: int = 3
    video: bool = True
    color: bool = False
    connect_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        try:
            check_host(self.host)
        except ValueError as exc:
            raise ValueError(f"ArDroneLink.host: {exc}") from None
        for name in ("at_port", "navdata_port", "video_port"):
            _check_port(name, getattr(self, name), lo=1)
        if self.local_navdata_port is not None:
            _check_port("local_navdata_port", self.local_navdata_port, lo=0)
        for name in ("at_period_s", "navdata_timeout_s", "ack_timeout_s", "connect_timeout_s"):
            _check_positive(name, getattr(self, name))
        for name in ("navdata_delay_s", "video_delay_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 <= v < 5.0):
                raise ValueError(f"ArDroneLink.{name} must be None or in [0, 5) s; got {v!r}")
        if not (isinstance(self.config_retries, int) and self.config_retries >= 0):
            raise ValueError(f"ArDroneLink.config_retries must be an integer >= 0; got {self.config_retries!r}")

    @classmethod
    def from_port_base(cls, base: int, *, host: str = "127.0.0.1") -> "ArDroneLink":
        """The drone's port layout shifted: navdata ``base``, video ``base + 1``, AT ``base + 2``
        (other options: ``dataclasses.replace`` the result)."""
        return cls(host=host, navdata_port=base, video_port=base + 1, at_port=base + 2)

    @classmethod
    def from_environment(cls, environ: dict[str, str] | None = None) -> "ArDroneLink":
        """Defaults, with ``LABDRONE_ARDRONE_HOST`` / ``LABDRONE_ARDRONE_PORT_BASE`` if set."""
        env = os.environ if environ is None else environ
        link = cls()
        if env.get("LABDRONE_ARDRONE_HOST"):
            try:
                host = check_host(env["LABDRONE_ARDRONE_HOST"])
            except ValueError as exc:
                raise ValueError(f"LABDRONE_ARDRONE_HOST: {exc}") from None
            link = replace(link, host=host)
        base = env.get("LABDRONE_ARDRONE_PORT_BASE")
        if base:
            try:
                b = int(base)
            except ValueError:
                raise ValueError(f"LABDRONE_ARDRONE_PORT_BASE: expected an integer port; got {base!r}") from None
            if not 1 <= b <= 65533:
                raise ValueError(f"LABDRONE_ARDRONE_PORT_BASE: expected 1..65533; got {b}")
            link = replace(cls.from_port_base(b, host=link.host))
        return link

    def delays(self, lab: "LabConfig | None") -> tuple[float, float]:
        """(navdata, video) delays (s) from capture to arrival: this link's values, else the lab's
        ``[sim.navdata]`` / ``[sim.video]`` ``delay_s``, else `DEFAULT_NAVDATA_DELAY_S` /
        `DEFAULT_VIDEO_DELAY_S`."""
        sim = getattr(lab, "sim", None)

        def one(value: float | None, section: str, default: float) -> float:
            if value is not None:
                return float(value)
            return float(getattr(sim, section).delay_s) if sim is not None else default

        return (one(self.navdata_delay_s, "navdata", DEFAULT_NAVDATA_DELAY_S),
                one(self.video_delay_s, "video", DEFAULT_VIDEO_DELAY_S))

    @property
    def on_loopback(self) -> bool:
        """The drone is on this machine (the emulator): ``localhost`` or a loopback address."""
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name
            return self.host == "localhost"


@dataclass(frozen=True)
class LinkStats:
    """Counters of the link (everything dropped is counted here, nothing raises)."""

    at_packets: int
    navdata_received: int
    navdata_malformed: int
    navdata_stale: int
    navdata_bootstrap: int
    navdata_triggers: int
    configs_acked: int
    configs_failed: int
    video_connects: int
    video_frames: int
    video_dropped_headers: int
    video_garbage_bytes: int
    video_decode_errors: int
    video_waiting_idr: int
    frames_superseded: int
    last_error: str

