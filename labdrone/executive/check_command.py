"""``labdrone check --drone ardrone[:HOST]``: pre-flight check of a real AR.Drone 2.0 (or the
emulator).

One line per check, PASS or FAIL, and with a FAIL what to do about it:

1. reachable: the video port (TCP 5555) accepts a connection;
2. firmware: ``version.txt`` from the drone's FTP port (TCP 5551, the navdata port - 3) is a 2.x
   version;
3. navdata: packets arrive (the start request answered) and keep arriving;
4. config: every setting the driver sends at connection (session ids, navdata mode, PCMD
   limits, camera) was acknowledged;
5. state: the state word shows no emergency, motor, cut-out, software or ultrasound fault, and
   the drone is not flying;
6. battery: at least ``--min-battery`` (default: the lab's return-home fraction);
7. video: H.264 frames decode.

The checks talk to the drone as ``labdrone run --drone ardrone`` does (`ArDroneClient`: it sends
"land" and "hover", so run it with the drone on the ground). Where the drone is: HOST (default
``LABDRONE_ARDRONE_HOST`` or 192.168.1.1), ``--port-base`` (default ``LABDRONE_ARDRONE_PORT_BASE``
or 5554: navdata; video +1, AT +2, FTP -3).

Exit status: 0 every check passed, 1 a check failed, 2 bad options or lab file.
"""

from __future__ import annotations

import argparse
import ftplib
import io
import math
import socket
import sys
import time
from dataclasses import replace

from labdrone.config_reader import LabConfigError
from labdrone.drone.ardrone2 import ArDroneClient, ArDroneLink
from labdrone.drone.types import StateBit

from .clock import WallClock
from .session import split_drone

__all__ = ["add_arguments", "run"]

_FTP_BELOW_NAVDATA = 3  # the drone's FTP port 5551 = navdata port 5554 - 3
_FAULTS = (StateBit.EMERGENCY, StateBit.MOTORS_PROBLEM, StateBit.CUTOUT, StateBit.SOFTWARE_FAULT,
           StateBit.ULTRASOUND_DEAF, StateBit.ANGLES_OUT_OF_RANGE, StateBit.USER_EMERGENCY)


def _drone(text: str) -> str | None:
    if text.partition(":")[0] != "ardrone":
        raise argparse.ArgumentTypeError(f"expected ardrone or ardrone:HOST; got {text!r}")
    try:
        return split_drone(text)[1]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _timeout(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds; got {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= 60):
        raise argparse.ArgumentTypeError(f"expected seconds in (0, 60]; got {text!r}")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction; got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1]; got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone check``."""
    parser.add_argument("--drone", type=_drone, default=None, metavar="ardrone[:HOST]",
                        help="the AR.Drone 2.0 to check (default host: LABDRONE_ARDRONE_HOST or 192.168.1.1)")
    parser.add_argument("--port-base", type=int, default=None, metavar="PORT",
                        help="navdata UDP port; video +1, AT +2, FTP -3 (default: LABDRONE_ARDRONE_PORT_BASE or 5554)")
    parser.add_argument("--timeout", type=_timeout, default=5.0, metavar="S", help="wait per check (default 5 s)")
    parser.add_argument("--min-battery", type=_fraction, default=None, metavar="FRACTION",
                        help="least charge to pass (default: the lab's failsafe battery_return_fraction)")
    parser.add_argument("--lab", metavar="TOML", help="lab description (default: the shipped trees/lab.toml)")


class _Report:
    def __init__(self) -> None:
        self.failed: list[str] = []
        self.count = 0

    def line(self, name: str, ok: bool, text: str, fix: str = "") -> bool:
        self.count += 1
        if not ok:
            self.failed.append(name)
        print(f"{'PASS' if ok else 'FAIL'} {name}: {text}" + (f"\n     -> {fix}" if fix and not ok else ""), flush=True)
        return ok


def _wait(predicate, timeout_s: float, poll_s: float = 0.05):
    end = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() >= end:
            return value
        time.sleep(poll_s)


def _firmware(host: str, port: int, timeout_s: float) -> str:
    ftp = ftplib.FTP()
    ftp.connect(host, port, timeout=timeout_s)
    try:
        ftp.login()
        buf = io.BytesIO()
        ftp.retrbinary("RETR version.txt", buf.write)
    finally:
        try:
            ftp.quit()
        except (OSError, ftplib.Error):
            ftp.close()
    return buf.getvalue().decode("ascii", "replace").strip()


def run(args: argparse.Namespace) -> int:
    """Run the checks; 0 all passed, 1 one failed, 2 bad options or lab."""
    from labdrone.lab import default_lab_path, load_lab

    try:
        lab = load_lab(args.lab if args.lab is not None else default_lab_path())
        link = ArDroneLink.from_environment()
        if args.port_base is not None:
            link = ArDroneLink.from_port_base(args.port_base, host=link.host)
        if args.drone is not None:
            link = replace(link, host=args.drone)
    except (LabConfigError, ValueError, OSError) as exc:
        print(f"labdrone check: {exc}", file=sys.stderr)
        return 2
    min_battery = args.min_battery if args.min_battery is not None else lab.failsafe.battery_return_fraction
    host, t = link.host, args.timeout
    ftp_port = link.navdata_port - _FTP_BELOW_NAVDATA
    report = _Report()
    print(f"labdrone check: AR.Drone 2.0 at {host} (navdata {link.navdata_port}, video {link.video_port}, "
          f"AT {link.at_port}, FTP {ftp_port})", flush=True)
    try:
        socket.create_connection((host, link.video_port), timeout=t).close()
        reachable = True
    except OSError as exc:
        reachable = False
        detail = exc.strerror or str(exc)
    if not report.line("reachable", reachable, f"{host} accepts TCP {link.video_port}" if reachable else
                       f"no TCP connection to {host}:{link.video_port} ({detail})",
                       "join the drone's Wi-Fi (ardrone2_...), check the address (ping it), power-cycle the drone"):
        print(f"labdrone check: {host} is not reachable; the other checks were not run")
        return 1
    try:
        version = _firmware(host, ftp_port, t)
        ok = version.split(".")[0] == "2"
        report.line("firmware", ok, f"{version} (ftp://{host}:{ftp_port}/version.txt)" if ok else
                    f"version.txt says {version!r}; expected a 2.x firmware (an AR.Drone 2.0)",
                    "update the drone with a 2.x firmware (FreeFlight), or check that this is an AR.Drone 2.0")
    except (OSError, ftplib.Error, EOFError) as exc:
        report.line("firmware", False, f"cannot read ftp://{host}:{ftp_port}/version.txt ({exc})",
                    "another FTP client may hold the port; power-cycle the drone")
    client = ArDroneClient(clock=WallClock(), lab=lab, link=replace(link, navdata_demo=True))
    try:
        first = _wait(client.poll_navdata, t)
        if report.line("navdata", bool(first), "packets arriving" if first else
                       f"no navdata on UDP {link.navdata_port} within {t:g} s "
                       f"({client.stats().navdata_malformed} malformed)",
                       "close other drone apps (FreeFlight, another labdrone): the drone streams to one client; "
                       "check no firewall drops UDP 5554"):
            time.sleep(1.0)
            more = client.poll_navdata()
            rate = len(more) / 1.0
            report.line("navdata rate", rate >= 5.0, f"{rate:.0f} packets/s (demo mode: ~15 expected)",
                        "Wi-Fi congestion or interference: move closer, change the Wi-Fi channel")
            samples = first + more
        else:
            samples = []
        _wait(lambda: client.configs_pending == 0, t)
        stats = client.stats()
        ok = client.configs_pending == 0 and stats.configs_failed == 0
        report.line("config", ok, f"{stats.configs_acked} settings acknowledged" if ok else
                    f"{stats.configs_failed} settings not acknowledged, {client.configs_pending} pending",
                    "another application holds a configuration session: close it and power-cycle the drone")
        if samples:
            s = samples[-1]
            faults = [b.name for b in _FAULTS if s.state & b]
            ok = not faults and not s.flying
            report.line("state", ok, f"{s.control_state.name}, no fault" if ok else
                        f"{'flying; ' if s.flying else ''}{', '.join(faults) or 'no fault'}",
                        "land; an emergency clears with the emergency toggle on the ground (restart the drone "
                        "if it stays); check the motors and propellers")
            report.line("battery", s.battery >= min_battery, f"{100 * s.battery:.0f} % (at least "
                        f"{100 * min_battery:.0f} % needed)", "charge or swap the battery")
        frame = _wait(client.latest_frame, t)
        if frame is not None:
            time.sleep(1.0)
            stats = client.stats()
            report.line("video", True, f"{frame.image.shape[1]}x{frame.image.shape[0]} frames decoding "
                        f"({stats.video_frames} received, {stats.video_decode_errors} decode errors)")
        else:
            stats = client.stats()
            report.line("video", False, f"no decoded frame within {t:g} s ({stats.video_frames} PaVE frames, "
                        f"{stats.video_dropped_headers} dropped, {stats.video_decode_errors} decode errors)",
                        "the drone serves video to one client: close other apps; check TCP 5555 is not blocked")
    finally:
        client.close()
    if report.failed:
        print(f"labdrone check: {len(report.failed)} of {report.count} checks failed ({', '.join(report.failed)})")
        return 1
    print(f"labdrone check: all {report.count} checks passed")
    return 0
