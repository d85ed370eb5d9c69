"""``labdrone show TREE``: print the tree; ``--dot FILE`` / ``--svg FILE`` write drawings."""

from __future__ import annotations

import argparse
import sys

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.builder import load_tree
from labdrone.bt.display import dot_tree, svg_tree, text_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.registry import NodeRegistry

from .errors_cli import report_tree_error
from .session import DEFAULT_DRONE, DroneUnavailable, open_session

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone show``."""
    parser.add_argument("tree", help="BehaviorTree.CPP v4 XML file")
    parser.add_argument("--tree", dest="tree_id", metavar="ID", help="which <BehaviorTree> to show")
    parser.add_argument("--stub-unknown", action="store_true",
                        help="draw unknown nodes (other projects' leaves, controls, decorators) as placeholders")
    parser.add_argument("--dot", metavar="FILE", help="also write Graphviz dot source to FILE")
    parser.add_argument("--svg", metavar="FILE", help="also write an SVG drawing to FILE")


def run(args: argparse.Namespace) -> int:
    """Print the tree and write the drawings asked for; exit status 0, or 2 on tree/file errors."""
    try:
        session = open_session(DEFAULT_DRONE)
    except DroneUnavailable as exc:
        print(f"labdrone show: {exc}", file=sys.stderr)
        return 2
    registry = drone_registry()
    try:
        tree = load_tree(args.tree, registry=registry, services=session.services, tree_id=args.tree_id,
                         stub_unknown=args.stub_unknown)
    except TreeError as exc:
        return report_tree_error(exc, prog="show")
    finally:
        session.close()
    sys.stdout.write(text_tree(tree))
    kinds = {decl.node_id: decl.kind for decl in registry}
    for path, render in ((args.dot, dot_tree), (args.svg, svg_tree)):
        if not path:
            continue
        try:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(render(tree, kinds=kinds))
        except OSError as exc:
            print(f"labdrone show: cannot write {path}: {exc.strerror}", file=sys.stderr)
            return 2
        print(f"wrote {path}")
    return 0
