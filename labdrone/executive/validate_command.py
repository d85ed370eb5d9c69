"""``labdrone validate TREE...``: load and build every tree of each file without running it.

Exit status 0 when every file is fine, 2 when any has a problem (each printed as
``file:line: what is wrong``). Nodes are built against the default drone's services, so a node
whose service is missing is reported too.
"""

from __future__ import annotations

import argparse
import sys

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.builder import build_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.registry import NodeRegistry
from labdrone.bt.xmldoc import load_document

from .errors_cli import report_tree_error
from .session import DEFAULT_DRONE, DroneUnavailable, open_session

__all__ = ["add_arguments", "run", "validate_file"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone validate``."""
    parser.add_argument("trees", nargs="+", metavar="TREE", help="BehaviorTree.CPP v4 XML files")
    parser.add_argument("--tree", dest="tree_id", metavar="ID",
                        help="check only this <BehaviorTree> (default: every tree of each file)")
    parser.add_argument("--stub-unknown", action="store_true",
                        help="accept unknown nodes as placeholders (report them instead of failing)")


def validate_file(path: str, *, registry: NodeRegistry, tree_id: str | None, stub_unknown: bool) -> list[str]:
    """Build every tree of ``path`` (or ``tree_id``); returns report lines. Raises TreeError."""
    document = load_document(path)
    ids = [tree_id] if tree_id is not None else sorted(document.trees)
    lines = [f"warning: {w}" for w in document.warnings]
    problems: list[TreeError] = []
    for tid in ids:
        session = open_session(DEFAULT_DRONE)
        try:
            tree = build_tree(document, registry=registry, services=session.services, tree_id=tid,
                              stub_unknown=stub_unknown)
        except TreeError as exc:
            problems.extend(e for e in exc.errors if str(e) not in {str(p) for p in problems})
            continue
        finally:
            session.close()
        lines.append(f"{path}: tree {tid!r} OK ({tree.node_count()} nodes)")
        for origin in tree.placeholders:
            lines.append(f"{origin.file}:{origin.line}: placeholder for unknown node {origin.node_id!r}")
    if problems:
        first = problems[0]
        first.errors = tuple(problems)
        raise first
    return lines


def run(args: argparse.Namespace) -> int:
    """Validate every file; exit status 0 if all are fine, 2 if any has a problem."""
    registry = drone_registry()
    status = 0
    for path in args.trees:
        try:
            for line in validate_file(path, registry=registry, tree_id=args.tree_id, stub_unknown=args.stub_unknown):
                print(line)
        except TreeError as exc:
            status = report_tree_error(exc, prog="validate")
        except DroneUnavailable as exc:
            print(f"labdrone validate: {exc}", file=sys.stderr)
            return 2
    return status
