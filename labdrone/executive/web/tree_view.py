"""The behaviour tree on the page: `svg_tree`'s drawing with an id on every node, and the statuses.

`labdrone.bt.display.svg_tree` draws one ``<g>`` per node, in pre-order (the order of
`labdrone.executive.record.node_paths`, the flight record's paths). `tree_svg` gives the k-th
``<g>`` the id ``n<k>`` and the class ``bt-node``, and a ``viewBox`` so the page can scale it;
the status stream refers to nodes by that index: `status_string` is one character per node
(``I`` invalid, ``R`` running, ``S`` success, ``F`` failure), the page colours node ``n<k>`` by
character ``k``. A flight record replays the same way (`TreeIndex.index_of` maps the record's
paths to indices).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from labdrone.bt.builder import BuiltTree
from labdrone.bt.display import svg_tree

from ..record import node_paths

__all__ = ["STATUS_CHARS", "TreeIndex", "tree_svg", "status_string"]

STATUS_CHARS = {Status.INVALID: "I", Status.RUNNING: "R", Status.SUCCESS: "S", Status.FAILURE: "F"}
_BY_NAME = {s.name: c for s, c in STATUS_CHARS.items()}
_SIZE = re.compile(r'^<svg ([^>]*?)width="(\d+)" height="(\d+)"')


@dataclass(frozen=True)
class TreeIndex:
    """The tree's nodes in pre-order with their flight-record paths and XML node IDs."""

    nodes: tuple[Behaviour, ...]
    paths: tuple[str, ...]
    node_ids: tuple[str, ...]

    @classmethod
    def of(cls, tree: BuiltTree) -> "TreeIndex":
        pairs = node_paths(tree.root)
        ids = tuple(tree.origins[n.id].node_id if n.id in tree.origins else type(n).__name__ for n, _ in pairs)
        return cls(tuple(n for n, _ in pairs), tuple(p for _, p in pairs), ids)

    def index_of(self) -> dict[str, int]:
        """Flight-record path -> node index."""
        return {p: i for i, p in enumerate(self.paths)}

    def as_dict(self) -> dict:
        return {"paths": list(self.paths), "node_ids": list(self.node_ids)}


def tree_svg(tree: BuiltTree, *, kinds: dict[str, str]) -> str:
    """`svg_tree` of ``tree`` with ``id="n<k>" class="bt-node"`` on the k-th node's ``<g>`` and a
    ``viewBox`` (see the module docstring).

    Raises ValueError when the drawing's node count is not the tree's (the drawing's layout
    changed): ids would then name the wrong nodes.
    """
    svg = svg_tree(tree, kinds=kinds)
    n = len(node_paths(tree.root))
    count = svg.count("<g>")
    if count != n:
        raise ValueError(f"tree_svg: svg_tree drew {count} <g> groups for a tree of {n} nodes; "
                         "expected one per node in pre-order")
    counter = iter(range(n))
    svg = re.sub(r"<g>", lambda _m: f'<g id="n{next(counter)}" class="bt-node">', svg)
    return _SIZE.sub(lambda m: f'<svg {m.group(1)}width="{m.group(2)}" height="{m.group(3)}" '
                               f'viewBox="0 0 {m.group(2)} {m.group(3)}"', svg, count=1)


def status_string(nodes: Sequence[Behaviour]) -> str:
    """One status character per node (see the module docstring)."""
    return "".join([STATUS_CHARS[n.status] for n in nodes])


def status_char(name: str) -> str:
    """The character of a status name (``"RUNNING"`` -> ``"R"``); ``I`` for an unknown name."""
    return _BY_NAME.get(name, "I")
