"""``labdrone run TREE``: build the tree against the chosen drone and fly it.

On SIGINT/SIGTERM the runner stops before its next tick, halts the tree and tells the drone to
land (the failsafe shutdown), then the drone link is closed. ``--record DIR`` writes the flight
record to ``DIR/flight_record.jsonl``; with ``--drone ardrone`` also the raw record of what the
drone sent (``drone.pcapng``, ``drone_ticks.jsonl``, ``drone_manifest.json``:
`labdrone.drone.ardrone2.recording`), which ``labdrone replay DIR`` flies again offline (`fly`).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Callable
from types import FrameType
from typing import Any

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.blackboard import Blackboard
from labdrone.bt.builder import load_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.registry import NodeRegistry
from labdrone.config_reader import LabConfigError
from labdrone.drone.types import ControlState

from .errors_cli import report_tree_error
from .mission_record import format_summary, settle, summarise, write_record
from .mission_session import MissionSetup, check_instrument, mission_entries
from .record import FlightRecord
from .runner import Runner
from .session import DEFAULT_DRONE, DRONES, DroneUnavailable, open_session, split_drone

__all__ = ["add_arguments", "run"]


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number; got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0; got {text!r}")
    return value


def _accepted(check: Callable[[str], object], text: str) -> str:
    """``text`` once ``check(text)`` accepts it; its ``ValueError`` becomes the option's error."""
    try:
        check(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _drone(text: str) -> str:
    return _accepted(split_drone, text)


def _entry(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    try:
        Blackboard.check_key(key.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not sep:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE; got {text!r}")
    return key.strip(), value


def _web_address(text: str) -> str:
    from .web.live import parse_web_address

    return _accepted(parse_web_address, text)


def _groot_port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65534:
        raise argparse.ArgumentTypeError(f"expected a port 1..65534 (PORT + 1 is used too) or 0 (any); got {text!r}")
    return port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone run``."""
    parser.add_argument("tree", help="BehaviorTree.CPP v4 XML file")
    parser.add_argument("--tree", dest="tree_id", metavar="ID", help="which <BehaviorTree> to run")
    names = sorted(n if n != "ardrone" else "ardrone[:HOST]" for n in DRONES)
    parser.add_argument("--drone", type=_drone, default=DEFAULT_DRONE, metavar="{" + ",".join(names) + "}",
                        help=f"what to fly (default: {DEFAULT_DRONE}); ardrone:HOST for an AR.Drone 2.0 at HOST "
                             "(default host: LABDRONE_ARDRONE_HOST or 192.168.1.1)")
    parser.add_argument("--max-time", type=_positive, default=None, metavar="S",
                        help="stop (and land) after S seconds of clock time")
    parser.add_argument("--rate-hz", type=_positive, default=30.0, metavar="HZ", help="tick rate (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of simulated randomness (default 0)")
    parser.add_argument("--lab", metavar="TOML", help="lab description (default: the shipped trees/lab.toml)")
    parser.add_argument("--record", metavar="DIR", help="write the flight record to DIR (flight_record.jsonl, "
                                                        "mission.npz/csv/json, truth.npz, telemetry.tlog, snapshots/); "
                                                        "with --drone ardrone also the raw record (drone.pcapng, "
                                                        "drone_ticks.jsonl, drone_manifest.json) that 'labdrone "
                                                        "replay DIR' flies again offline")
    parser.add_argument("--set", dest="entries", action="append", default=[], metavar="KEY=VALUE",
                        type=_entry, help="write a string entry to the root blackboard before the first tick "
                                          "(repeatable; read by ports as {KEY})")
    parser.add_argument("--trace", action="store_true", help="print every node status change as it happens")
    parser.add_argument("--instrument", metavar="NAME", help="instrument to inspect (default: the lab's first; "
                                                              "a MISSION_START/USER_1 ground command may change it)")
    parser.add_argument("--inspect-s", type=_positive, metavar="S", help="inspection time (default: the lab's inspect_s)")
    parser.add_argument("--mavlink", metavar="URL", help="MAVLink telemetry endpoint, e.g. udpout:127.0.0.1:14550")
    parser.add_argument("--video", action="append", default=[], metavar="TARGET",
                        help="camera video: udp://HOST:PORT (MPEG-TS), rtp://HOST:PORT (RTP H.264, QGroundControl "
                             "port 5600) and/or a recording file (.mp4, .mkv, .ts); repeatable")
    parser.add_argument("--student", metavar="SOURCE",
                        help="watch the student: a webcam video file, a synthetic-student script (.toml, e.g. "
                             "trees/students/confused.toml) or camera:N; the state goes to the blackboard "
                             "(student_state, student_masses), MAVLink (st_* values, STATUSTEXT) and the record")
    parser.add_argument("--web", metavar="[HOST:]PORT", type=_web_address,
                        help="serve the student's page (live camera, stages, tree, controls; one student in "
                             "control at a time, session tokens: labdrone.executive.web) on PORT, on loopback "
                             "unless the lab's [web] host says otherwise")
    parser.add_argument("--groot", nargs="?", const=1667, type=_groot_port, metavar="PORT",
                        help="serve the Groot2 live monitor (BehaviorTree.CPP's protocol: Groot2, btview) on PORT "
                             "and PORT+1 (default 1667; 0: any free pair), read-only: no breakpoints")
    parser.add_argument("--groot-host", default="127.0.0.1", metavar="ADDRESS",
                        help="address the Groot2 monitor listens on (default 127.0.0.1; 0.0.0.0: every interface)")
    parser.add_argument("--quiet", action="store_true", help="print only the final lines")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="realtime", action="store_true", default=None,
                      help="pace the simulator to the wall clock (the default with --mavlink, --web or --groot: a "
                           "ground station's heartbeats, link timeout and stream rates, a student's video, a "
                           "monitor's view are in real seconds)")
    pace.add_argument("--fast", dest="realtime", action="store_false",
                      help="simulate as fast as possible (the default without --mavlink, --web and --groot)")


def run(args: argparse.Namespace) -> int:
    """Fly the tree; exit status 0 success, 1 mission failed or stopped by max-time, 2 bad input, 130 signal."""
    return fly(args)


def run_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """What a raw record keeps of the run's arguments to fly it again (JSON-ready; paths absolute,
    the lab resolved to the file read)."""
    from labdrone.lab import default_lab_path

    return {"tree": os.path.abspath(args.tree), "tree_id": args.tree_id,
            "lab": os.path.abspath(args.lab if args.lab is not None else str(default_lab_path())),
            "instrument": args.instrument, "inspect_s": args.inspect_s, "entries": [list(e) for e in args.entries],
            "rate_hz": args.rate_hz, "max_time": args.max_time, "seed": args.seed, "drone": args.drone,
            "mavlink": args.mavlink, "video": list(args.video), "student": args.student, "web": args.web,
            "groot": args.groot, "tlog": bool(args.record)}


def fly(args: argparse.Namespace, *, replay: Any = None, prog: str = "run",
        on_session: Callable[[Any], None] | None = None) -> int:
    """`run` on ``args`` (``labdrone run``'s options); ``replay``: a loaded raw record
    (`labdrone.drone.ardrone2.replay.DroneRecord`) flown instead of ``args.drone``; ``on_session``
    is handed the session once open (the replay reads its drone's and clock's counts)."""
    setup = MissionSetup(instrument=args.instrument, inspect_s=args.inspect_s, mavlink_url=args.mavlink,
                         tlog_path=os.path.join(args.record, "telemetry.tlog") if args.record else None,
                         quiet=args.quiet, video=tuple(args.video), student=args.student, web=args.web)
    recorder = None
    drone_name = args.drone.partition(":")[0]  # ardrone:HOST -> ardrone
    try:
        if args.record:
            os.makedirs(args.record, exist_ok=True)
        if args.record and drone_name == "ardrone" and replay is None:
            from labdrone.drone.ardrone2.recording import RawRecorder

            recorder = RawRecorder(args.record, run=run_arguments(args))
        watched = args.mavlink is not None or args.web is not None or args.groot is not None
        realtime = watched if args.realtime is None else args.realtime
        session = open_session(args.drone, seed=args.seed, lab_path=args.lab, mission=setup, realtime=realtime,
                               recorder=recorder, replay=replay)
    except LabConfigError:
        if recorder is not None:
            recorder.close()
        raise  # reported by the CLI with the file and the key
    except (DroneUnavailable, OSError, ValueError) as exc:  # ValueError: a --video target
        if recorder is not None:
            recorder.close()
        print(f"labdrone {prog}: {exc}", file=sys.stderr)
        return 2
    if on_session is not None:
        on_session(session)
    services = session.services
    groot = None
    try:
        try:
            blackboard = Blackboard()
            mission = services.mission
            if mission is not None:
                mission.blackboard = blackboard
                for key, value in mission_entries(mission).items():
                    blackboard.set(key, value)
            for key, value in args.entries:
                blackboard.set(key, value)
            if mission is not None:
                check_instrument(mission.lab, blackboard.get("instrument"), where="--set instrument")
            tree = load_tree(args.tree, registry=drone_registry(), services=services, tree_id=args.tree_id,
                             blackboard=blackboard)
        except TreeError as exc:
            return report_tree_error(exc, prog=prog)
        except ValueError as exc:  # --set instrument=NAME naming no instrument of the lab
            print(f"labdrone {prog}: {exc}", file=sys.stderr)
            return 2
        for warning in tree.document.warnings:
            print(f"warning: {warning}", file=sys.stderr)
        if args.web is not None:
            from .web import WebUnavailable, attach_web

            try:
                attach_web(args.web, session=session, tree=tree, registry=drone_registry(), record=args.record)
            except WebUnavailable as exc:
                print(f"labdrone run: {exc}", file=sys.stderr)
                return 2
        if args.groot is not None:
            from .groot_server import GrootServer, GrootUnavailable

            try:
                groot = GrootServer(tree, registry=drone_registry(), port=args.groot, host=args.groot_host).start()
            except (GrootUnavailable, ValueError) as exc:  # ValueError: a tree the monitor cannot number
                print(f"labdrone run: --groot: {exc}", file=sys.stderr)
                return 2
            session.after_tick.append(groot.after_tick)
            print(f"groot2: {groot.endpoint} (publisher {groot.port + 1})", flush=True)
        stream = None
        if args.record:
            stream = open(os.path.join(args.record, "flight_record.jsonl"), "w", encoding="utf-8")
        try:
            ids = {k: o.node_id for k, o in tree.origins.items()}
            record = FlightRecord(tree.root, stream=stream, keep=False, node_ids=ids,
                                  echo=print if args.trace else None)
            runner = Runner(tree.root, services=services, rate_hz=args.rate_hz, max_time=args.max_time,
                            before_tick=session.before_tick, after_tick=session.after_tick, record=record)
            result = _run_with_signals(runner)
        finally:
            if stream is not None:
                stream.close()
        summary, calls = None, ""
        if mission is not None and mission.stage != "IDLE":
            t_end = settle(services.drone, result.t_end) if session.simulated else result.t_end
            outcome = "completed" if result.ok else ("interrupted" if result.reason.startswith("stopped") else "failed")
            truth = None
            if drone_name == "ardrone":
                truth = _emulator_truth(services.clock, host=services.drone.link.host)
            summary = summarise(mission, outcome=outcome, reason=result.reason, t_end=t_end, truth=truth)
            if args.record:
                write_record(args.record, mission, summary, truth=truth)
            calls = _teacher_calls(mission, truth if truth is not None else getattr(services.drone, "truth", None))
    finally:
        if groot is not None:
            groot.stop()
        session.close()
    for problem in record.sink_errors:
        print(f"warning: {problem}", file=sys.stderr)
    if not args.quiet:
        print(f"tree {tree.tree_id!r} ({tree.node_count()} nodes) on the {args.drone} drone: "
              f"{result.ticks} ticks, {result.t_end:.2f} s {'simulated' if session.simulated else 'wall'} "
              f"time, {record.changes} status changes")
    print(f"{result.reason}: root {result.status.name}" + (" (failsafe landing)" if result.landed_by_failsafe else ""))
    if summary is not None:
        print(format_summary(summary))
    if calls:
        print(calls)
    if result.reason.startswith("stopped"):
        return 130
    return 0 if result.ok else 1


def _teacher_calls(mission: Any, truth: Any) -> str:
    """The summary's lines of the run's teacher calls (with the ground truth's figures when there
    is one); empty without a teacher service or without a call."""
    teacher = getattr(mission, "teacher", None)
    if teacher is None or not teacher.log.calls:
        return ""
    from .teacher_record import call_figures, format_call_figures

    return format_call_figures(call_figures(mission, truth))


def _emulator_truth(clock: Any, *, host: str, land_wait_s: float = 10.0) -> Any:
    """The AR.Drone emulator's ground truth (its side channel, `ardrone2.truth_channel`, looked for
    at the drone's ``host``) once it reports the drone down (at most ``land_wait_s`` s), or None: a
    real drone has no such channel."""
    from labdrone.drone.ardrone2.truth_channel import fetch_truth, truth_address_from_environment

    try:
        address = truth_address_from_environment(host=host)
    except ValueError as exc:
        print(f"warning: {exc}", file=sys.stderr)
        return None
    if address is None:
        return None
    end = clock.now() + land_wait_s
    while True:
        try:
            truth = fetch_truth(address, now=clock.now)
        except OSError:
            return None
        down = len(truth) > 0 and truth.control_states[-1] in (ControlState.LANDED, ControlState.DEFAULT)
        if down or clock.now() >= end:
            return truth
        clock.sleep_until(clock.now() + 0.2)


def _run_with_signals(runner: Runner):  # type: ignore[no-untyped-def]
    def handler(signum: int, frame: FrameType | None) -> None:
        runner.request_stop(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return runner.run()
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
