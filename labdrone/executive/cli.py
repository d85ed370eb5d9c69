"""The ``labdrone`` command: a table of subcommands, each a lazily imported module.

Every subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; only the
module of the command asked for is imported, so one broken or heavy subsystem does not slow
or break the others. Adding a command is one line in `COMMANDS`.

Exit status: 0 success, 1 the mission/check failed, 2 bad input (tree file errors, bad options),
130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Mapping
from types import MappingProxyType

__all__ = ["COMMANDS", "main"]

# BLAS single-threaded, before any command imports numpy: the executive's numerical work is small
# matrices (the EKF, PnP, the face model's least squares), where OpenBLAS's threads only cost —
# on 2 cores under load they turn a 0.1 ms solve into 100 ms. A user's setting is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# OpenCV single-threaded too (read when cv2 is first imported): its images here are 640x360 and
# the regions it aligns smaller, where its thread pool costs more than it saves. A simulated
# mission on 2 cores: 32.7 s wall and 32.7 s CPU with one thread, 35.1 s and 45.5 s with two.
os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")

# name -> (module, one-line help)
COMMANDS: Mapping[str, tuple[str, str]] = MappingProxyType({
    "run": ("labdrone.executive.run_command", "fly a mission tree against a drone (see --drone)"),
    "validate": ("labdrone.executive.validate_command", "check tree files without running them"),
    "show": ("labdrone.executive.show_command", "print a tree; write it as dot or SVG"),
    "nodes": ("labdrone.executive.nodes_command", "list the registered nodes; write a Groot2 TreeNodesModel"),
    "tune": ("labdrone.autopilot.tune_command", "analyse and check the autopilot loops"),
    "template": ("labdrone.perception.template_command", "make an instrument/pad template from a photograph"),
    "report": ("labdrone.executive.report_command", "plot a mission flight record (PNGs) and print its summary"),
    "affect": ("labdrone.executive.affect_command",
               "the student's state (face, head pose, cues, Dempster-Shafer fusion) from a video or script"),
    "web-token": ("labdrone.executive.web.tokens",
                  "mint a session token for the web page (HMAC-SHA256 with the lab's secret)"),
    "markers": ("labdrone.perception.markers_command",
                "print marker boards (PNG at a DPI); survey their poses in the lab from photos"),
    "navdata": ("labdrone.executive.navdata_command", "decode captured navdata (pcap/pcapng, raw packets)"),
    "video": ("labdrone.executive.video_command", "decode captured video (pcap/pcapng, raw TCP 5555 dump)"),
    "check": ("labdrone.executive.check_command",
              "pre-flight check of an AR.Drone 2.0: link, firmware, navdata, battery, video"),
    "replay": ("labdrone.executive.replay_command",
               "run a recorded real flight (raw navdata and video) through the estimator, trackers and mission"),
    "experiment": ("labdrone.executive.experiments.command",
                   "reproduce one of the thesis' experiments (kicks, z-kick, moving-instrument, full, slam-vs-homography)"),
    "campaign": ("labdrone.executive.campaign.command",
                 "fly the mission or an experiment over many seeds (process pool, or a Ray cluster with --ray)"),
})


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="labdrone", description="Behaviour-tree mission executive for the AR.Drone 2.0 of a remote lab.")
    parser.add_argument("--version", action="version", version=f"labdrone {_version()}")
    return parser


def _version() -> str:
    from labdrone import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = next((a for a in args_in if not a.startswith("-")), None)
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            try:
                module = importlib.import_module(module_name)
            except ImportError as exc:
                print(f"labdrone {name}: this command is not available ({exc})", file=sys.stderr)
                return 2
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    try:
        args = parser.parse_args(args_in)
    except SystemExit as exc:  # argparse exits 2 on bad options, 0 on --help
        return int(exc.code or 0)
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        print("labdrone: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (``| head``): exit quietly, as Python's docs advise
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
