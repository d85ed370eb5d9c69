"""Writing a ``<TreeNodesModel>`` of our leaves, so Groot2 shows the LabDrone palette.

BT.CPP's own leaves (AlwaysSuccess, Script...) and every control node and decorator are known to
Groot2 and left out. Port types are written with the C++ names Groot2 displays.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from xml.sax.saxutils import escape, quoteattr

from .leaves import BUILTIN_LEAVES
from .registry import NodeRegistry

__all__ = ["BTCPP_TYPE_NAMES", "tree_nodes_model_xml"]

BTCPP_TYPE_NAMES: Mapping[str, str] = MappingProxyType({
    "float": "double",
    "int": "int",
    "bool": "bool",
    "str": "std::string",
    "enum": "std::string",
    "duration": "double",
    "msec": "unsigned int",
    "any": "AnyTypeAllowed",
})

_TAGS = MappingProxyType({"input": "input_port", "output": "output_port", "inout": "inout_port"})


def tree_nodes_model_xml(registry: NodeRegistry) -> str:
    """A complete ``<root BTCPP_format="4">`` document holding one TreeNodesModel."""
    builtin = {cls.NODE_ID for cls in BUILTIN_LEAVES}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<root BTCPP_format="4">', "  <TreeNodesModel>"]
    for decl in registry:
        if decl.kind not in ("Action", "Condition") or decl.node_id in builtin:
            continue
        if decl.description:
            lines.append(f"    <!-- {escape(decl.description).replace('--', '- -')} -->")
        if not decl.ports:
            lines.append(f"    <{decl.kind} ID={quoteattr(decl.node_id)}/>")
            continue
        lines.append(f"    <{decl.kind} ID={quoteattr(decl.node_id)}>")
        for port in decl.ports:
            attrs = f"name={quoteattr(port.name)} type={quoteattr(BTCPP_TYPE_NAMES[port.type])}"
            if port.has_default:
                attrs += f" default={quoteattr(str(port.default))}"
            lines.append(f"      <{_TAGS[port.direction]} {attrs}>{escape(port.description)}</{_TAGS[port.direction]}>")
        lines.append(f"    </{decl.kind}>")
    lines += ["  </TreeNodesModel>", "</root>", ""]
    return "\n".join(lines)
