"""``labdrone nodes``: list every registered node with its ports; ``--groot FILE`` writes the
TreeNodesModel Groot2 reads."""

from __future__ import annotations

import argparse
import sys

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.groot import tree_nodes_model_xml
from labdrone.bt.registry import NodeRegistry

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone nodes``."""
    parser.add_argument("--groot", metavar="FILE",
                        help="write a Groot2 TreeNodesModel of our leaves to FILE ('-': stdout)")
    parser.add_argument("--kind", choices=("Action", "Condition", "Control", "Decorator"), help="list only this kind")


def run(args: argparse.Namespace) -> int:
    """List the registry, or write the Groot2 model; exit status 0, or 2 if FILE cannot be written."""
    registry = drone_registry()
    if args.groot:
        text = tree_nodes_model_xml(registry)
        if args.groot == "-":
            sys.stdout.write(text)
        else:
            try:
                with open(args.groot, "w", encoding="utf-8") as fh:
                    fh.write(text)
            except OSError as exc:
                print(f"labdrone nodes: cannot write {args.groot}: {exc.strerror}", file=sys.stderr)
                return 2
            print(f"wrote {args.groot}")
        return 0
    for decl in registry:
        if args.kind and decl.kind != args.kind:
            continue
        services = f"  [needs {', '.join(decl.services)}]" if decl.services else ""
        print(f"{decl.node_id} ({decl.kind}){services}: {decl.description}")
        for port in decl.ports:
            default = f" = {port.default}" if port.has_default else (" (required)" if port.required else "")
            bounds = ""
            if port.minimum is not None or port.maximum is not None:
                low = "-inf" if port.minimum is None else f"{port.minimum:g}"
                high = "inf" if port.maximum is None else f"{port.maximum:g}"
                bounds = f" in [{low}, {high}]"
            print(f"    {port.direction} {port.name}: {port.type}{bounds}{default}  {port.description}")
    return 0
