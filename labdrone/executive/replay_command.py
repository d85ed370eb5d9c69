"""``labdrone replay RECORD``: fly a recorded AR.Drone 2.0 flight again, offline.

RECORD is the ``--record DIR`` of ``labdrone run TREE --drone ardrone`` (its raw record:
``drone.pcapng``, ``drone_ticks.jsonl``, ``drone_manifest.json``; `labdrone.drone.ardrone2.
recording`). The replay runs the recorded tree (``--tree FILE``: another one) with the recorded
lab, mission setup and blackboard entries through the same executive as a flight (estimator,
trackers, mission context, telemetry log) against a `ReplayDrone`: the recorded navdata and video
are decoded again by the client's own code and handed over at the calls and clock times of the
flight (`labdrone.drone.ardrone2.replay`); its commands are counted and discarded. It writes the
flight's record (flight_record.jsonl, mission.npz/csv/json, telemetry.tlog, snapshots/) into
``--out`` (default ``RECORD/replay``) and prints what ``labdrone run`` prints, then the replay's
own counts. The recorded ``--student``, ``--web``, ``--groot`` and ``--video`` outputs are not
replayed (a warning says so).

``--json`` prints one JSON object instead: the exit status, the mission summary, the printed
text, the replay's counts (clock readings and mismatches, samples and frames handed over,
commands discarded, cut-short record items).

Exit status: that of the run (0 success, 1 mission failed or stopped by max-time); 2 the record
is missing files, corrupt or has a bad field, or the tree/lab it names cannot be read.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import sys
from typing import Any

from labdrone.drone.ardrone2.replay import RecordError, load_record

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone replay``."""
    parser.add_argument("record", metavar="RECORD",
                        help="raw record directory (labdrone run TREE --drone ardrone --record DIR)")
    parser.add_argument("--out", metavar="DIR", help="write the replay's flight record to DIR (default RECORD/replay)")
    parser.add_argument("--tree", metavar="FILE", help="fly this tree instead of the recorded one")
    parser.add_argument("--json", action="store_true", help="print one JSON object (summary and replay counts)")


def _fail(text: str) -> int:
    print(f"labdrone replay: {text}", file=sys.stderr)
    return 2


def _namespace(record: Any, *, tree: str | None, out: str, quiet: bool) -> argparse.Namespace:
    """``labdrone run``'s options for the recorded run (no live outputs; the record into ``out``)."""
    r = record.run
    return argparse.Namespace(
        tree=tree if tree is not None else r["tree"], tree_id=None if tree is not None else r["tree_id"],
        drone="replay", max_time=r["max_time"], rate_hz=float(r["rate_hz"]), seed=r["seed"], lab=r["lab"],
        record=out, entries=[tuple(e) for e in r["entries"]], trace=False, instrument=r["instrument"],
        inspect_s=r["inspect_s"], mavlink=None, video=[], student=None, web=None, groot=None,
        groot_host="127.0.0.1", quiet=quiet, realtime=False)


def _counts(session: Any, record: Any) -> dict[str, Any]:
    drone, clock = session.services.drone, session.services.clock
    return {"clock_readings": clock.readings, "clock_mismatches": clock.mismatches,
            "first_mismatch_t": clock.first_mismatch,
            "waits_replayed": min(clock.segment_index, len(record.segments) - 1),
            "waits_recorded": len(record.segments) - 1,
            "navdata_datagrams": len(record.datagrams), "navdata_malformed": drone.malformed,
            "navdata_samples_handed": drone.samples_handed, "video_chunks": len(record.chunks),
            "frames_decoded": drone.decoded, "frames_handed": drone.frames_handed, "missing": drone.missing,
            "commands_discarded": dict(drone.commands), "truncated": dict(record.truncated),
            "record_complete": bool(record.manifest.get("complete"))}


def run(args: argparse.Namespace) -> int:
    """Replay RECORD; exit status as ``labdrone run``, 2 for a bad record."""
    try:
        record = load_record(args.record)
    except RecordError as exc:
        return _fail(str(exc))
    out = args.out if args.out is not None else os.path.join(args.record, "replay")
    if os.path.abspath(out) == os.path.abspath(args.record):
        return _fail(f"--out {out}: is the record itself; the replay's record would overwrite the flight's")
    manifest = os.path.join(args.record, "drone_manifest.json")
    tree = args.tree if args.tree is not None else record.run["tree"]
    if not os.path.isfile(tree):
        where = "--tree" if args.tree is not None else f"{manifest}: field run.tree"
        return _fail(f"{where}: no tree file {tree}")
    if record.run["lab"] is not None and not os.path.isfile(record.run["lab"]):
        return _fail(f"{manifest}: field run.lab: no lab description {record.run['lab']}")
    skipped = [k for k in ("student", "web", "groot") if record.run.get(k) is not None] + \
        (["video"] if record.run.get("video") else [])
    if skipped:
        print(f"warning: the flight had --{', --'.join(skipped)}; the replay runs without them (the executive's "
              "path may differ: see clock_mismatches)", file=sys.stderr)

    from .run_command import fly

    opened: list[Any] = []
    ns = _namespace(record, tree=args.tree, out=out, quiet=args.json)
    text = io.StringIO()
    with contextlib.redirect_stdout(text) if args.json else contextlib.nullcontext():
        status = fly(ns, replay=record, prog="replay", on_session=opened.append)
    if not opened:
        if args.json:
            print(json.dumps({"exit_status": status, "text": text.getvalue()}))
        return status
    counts = _counts(opened[0], record)
    if args.json:
        summary = None
        path = os.path.join(out, "mission.json")
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as fh:
                summary = json.load(fh).get("summary")
        print(json.dumps({"exit_status": status, "record": args.record, "out": out, "summary": summary,
                          "text": text.getvalue(), "replay": counts},
                         default=lambda v: None if isinstance(v, float) and not math.isfinite(v) else str(v)))
        return status
    c = counts
    cmds = ", ".join(f"{k} {v}" for k, v in c["commands_discarded"].items())
    cut = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in c["truncated"].items() if v) or "nothing"
    print(f"replay of {args.record} into {out}: {c['waits_replayed']} of {c['waits_recorded']} waits, "
          f"{c['clock_readings']} clock readings, {c['clock_mismatches']} mismatches"
          + ("" if c["first_mismatch_t"] is None else f" (from t = {c['first_mismatch_t']:.3f} s)") + "; "
          f"{c['navdata_samples_handed']} navdata samples from {c['navdata_datagrams']} datagrams, "
          f"{c['frames_handed']} frames handed ({c['frames_decoded']} decoded from {c['video_chunks']} chunks), "
          f"{c['missing']} missing; commands discarded: {cmds}; cut short: {cut}"
          + ("" if c["record_complete"] else "; the record is not complete (the flight ended abruptly)"))
    return status
