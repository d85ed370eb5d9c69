"""labdrone.bt: BehaviorTree.CPP v4 XML trees loaded onto py_trees, knowing nothing of drones.

Everything a BT.CPP v4 tree (as Groot2 writes it) needs to load and tick on py_trees: the XML
document and its includes (`load_document`), the builder (`build_tree`, `load_tree`), the node
registry and its TreeNodesModel (`NodeRegistry`, `tree_nodes_model_xml`), the Script language
(`compile_script`), ports and the blackboard (`PortSpec`, `Blackboard`), the leaf base class
(`Leaf`), BT.CPP's SKIPPED status (`outcome`, `SKIPPED`), and BT.CPP's built-in controls,
decorators, leaves and pre/post conditions (`NodeRegistry.builtin`). Errors in tree files are `TreeError` (``file:line: what is wrong``).
It imports py_trees and the standard library only: an application registers its own leaves
(`NodeRegistry.register_leaf`) and hands its own services to the builder (`Services`). The
BT.CPP -> py_trees mapping and every intended difference are in docs/bt_mapping.md.
"""

from .base import Leaf, SupportsNow, fail_on_port_error
from .blackboard import Blackboard
from .builder import BuiltTree, Origin, build_tree, choose_tree, load_tree
from .display import dot_tree, svg_tree, text_tree
from .errors import TreeError
from .groot import tree_nodes_model_xml
from .ports import NO_DEFAULT, PORT_TYPES, Literal, PortError, PortSpec, PortValues, Ref, check_port_value
from .registry import NodeDecl, NodeRegistry, ServiceProvider, Services
from .script import Script, ScriptError, compile_script
from .skipping import SKIPPED, Outcome, is_skipped, mark_skipped, outcome
from .xmldoc import Document, load_document

__all__ = [
    "Leaf",
    "SupportsNow",
    "fail_on_port_error",
    "Blackboard",
    "BuiltTree",
    "Origin",
    "build_tree",
    "choose_tree",
    "load_tree",
    "dot_tree",
    "svg_tree",
    "text_tree",
    "TreeError",
    "tree_nodes_model_xml",
    "NO_DEFAULT",
    "PORT_TYPES",
    "Literal",
    "PortError",
    "PortSpec",
    "PortValues",
    "Ref",
    "check_port_value",
    "NodeDecl",
    "NodeRegistry",
    "ServiceProvider",
    "Services",
    "Script",
    "ScriptError",
    "compile_script",
    "SKIPPED",
    "Outcome",
    "is_skipped",
    "mark_skipped",
    "outcome",
    "Document",
    "load_document",
]
