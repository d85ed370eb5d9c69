"""labdrone.executive: BehaviorTree.CPP v4 XML trees loaded onto py_trees, and the tick loop.

Load and build: `load_tree` (or `load_document` + `build_tree`) with a `NodeRegistry` and the
`Services` the nodes take; run: `Runner` on a `SimClock` or `WallClock`, writing a
`FlightRecord`. Errors in tree files are `TreeError` (``file:line: what is wrong``). The CLI is
`labdrone.executive.cli.main`. The BT.CPP -> py_trees mapping is in docs/bt_mapping.md.
"""

from .builder import BuiltTree, Origin, build_tree, choose_tree, load_tree
from .clock import Clock, SimClock, WallClock
from .errors import TreeError
from .record import FlightRecord, node_paths
from .registry import NodeDecl, NodeRegistry, Services
from .runner import Hook, Runner, RunResult
from .script import Script, ScriptError, compile_script
from .xmldoc import Document, load_document

__all__ = [
    "BuiltTree",
    "Origin",
    "build_tree",
    "choose_tree",
    "load_tree",
    "load_document",
    "Document",
    "Clock",
    "SimClock",
    "WallClock",
    "TreeError",
    "FlightRecord",
    "node_paths",
    "NodeDecl",
    "NodeRegistry",
    "Services",
    "Hook",
    "Runner",
    "RunResult",
    "Script",
    "ScriptError",
    "compile_script",
]
