"""What ``labdrone navdata`` and ``labdrone video`` share: reading the capture, the refusals
with exit status 2, and one report per packet or frame as text or a JSON line.

Both commands read FILE with a reader of `labdrone.drone.ardrone2.capture` (``args.file``,
``args.port``). A `CaptureError` (unreadable file, not a capture, corrupt) is printed on stderr
as ``labdrone PROG: message`` and the command exits 2, as it does when the capture holds none of
the traffic asked for. ``--json`` prints each report as one JSON line (non-finite floats as
strings: `decode.json_safe`); ``--summary`` prints none of them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from labdrone.drone.ardrone2.decode import json_safe
from labdrone.drone.ardrone2.errors import CaptureError

__all__ = ["refuse", "read_capture", "print_json", "print_report"]


def refuse(prog: str, text: str) -> int:
    """Print ``labdrone PROG: text`` on stderr; returns the exit status 2."""
    print(f"labdrone {prog}: {text}", file=sys.stderr)
    return 2


def read_capture(prog: str, reader: Callable[..., Any], args: argparse.Namespace) -> Any | None:
    """``reader(args.file, port=args.port)``, or None once a `CaptureError` is reported (`refuse`)."""
    try:
        return reader(args.file, port=args.port)
    except CaptureError as exc:
        refuse(prog, str(exc))
        return None


def print_json(obj: object) -> None:
    """One JSON line of ``obj``."""
    print(json.dumps(json_safe(obj)))


def print_report(rep: dict, args: argparse.Namespace, as_text: Callable[[dict], None]) -> None:
    """One packet's or frame's report: a JSON line with ``--json``, ``as_text`` otherwise, nothing
    with ``--summary``."""
    if args.summary:
        return
    if args.json:
        print_json(rep)
    else:
        as_text(rep)
