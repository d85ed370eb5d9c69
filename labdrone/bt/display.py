"""Drawing a built tree: unicode text, Graphviz dot, and a self-contained SVG.

The SVG is laid out here (leaves left to right in tree order, each parent centred over its
children) so ``labdrone show --svg`` needs no Graphviz binary; ``--dot`` writes the same tree
for ``dot -Tpng`` where Graphviz is installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import escape

from py_trees.behaviour import Behaviour

from .builder import BuiltTree, Origin

__all__ = ["text_tree", "dot_tree", "svg_tree"]

_SHAPES = {"Control": "box", "Decorator": "octagon", "Condition": "ellipse", "Action": "box"}
_COLOURS = {"Control": "#cfe2ff", "Decorator": "#e2d9f3", "Condition": "#fff3cd", "Action": "#d1e7dd",
            "Placeholder": "#f8d7da"}


def _kind(node: Behaviour, origin: Origin | None, registry_kinds: dict[str, str]) -> str:
    if origin is not None and origin.placeholder:
        return "Placeholder"
    if origin is not None and origin.node_id in registry_kinds:
        return registry_kinds[origin.node_id]
    if node.children:
        return "Control" if len(node.children) > 1 else "Decorator"
    return "Action"


def _label(node: Behaviour, origin: Origin | None) -> str:
    node_id = origin.node_id if origin is not None else type(node).__name__
    extra = "" if node.name == node_id else f" \"{node.name}\""
    ports = getattr(node, "ports", None)
    described = ports.describe() if ports is not None and hasattr(ports, "describe") else {}
    attrs = getattr(node, "attributes", None) or {}
    fields = {**described, **attrs}
    port_text = (" " + " ".join(f"{k}={v}" for k, v in fields.items())) if fields else ""
    mark = " [placeholder]" if origin is not None and origin.placeholder else ""
    return f"{node_id}{extra}{port_text}{mark}"


def text_tree(tree: BuiltTree, *, with_location: bool = True) -> str:
    """Unicode drawing: one node a line with ID, name, ports and ``file:line``."""
    lines: list[str] = []

    def visit(node: Behaviour, prefix: str, tail: str) -> None:
        origin = tree.origins.get(node.id)
        where = f"   ({origin.file}:{origin.line})" if with_location and origin is not None else ""
        lines.append(f"{prefix}{tail}{_label(node, origin)}{where}")
        child_prefix = prefix + ("" if not tail else ("    " if tail == "└── " else "│   "))
        for i, child in enumerate(node.children):
            visit(child, child_prefix, "└── " if i == len(node.children) - 1 else "├── ")

    visit(tree.root, "", "")
    return "\n".join(lines) + "\n"


def _dot_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def dot_tree(tree: BuiltTree, *, kinds: dict[str, str]) -> str:
    """Graphviz dot source of the tree (``kinds``: node ID -> registry kind, for shapes)."""
    out = [f"digraph {_dot_string(tree.tree_id)} {{", "  node [fontname=\"Helvetica\", style=filled];"]
    index: dict[object, int] = {}
    for i, node in enumerate(n for n in _preorder(tree.root)):
        index[node.id] = i
        origin = tree.origins.get(node.id)
        kind = _kind(node, origin, kinds)
        shape = _SHAPES.get(kind, "box")
        label = _dot_string(_label(node, origin))
        out.append(f"  n{i} [label={label}, shape={shape}, fillcolor=\"{_COLOURS[kind]}\"];")
    for node in _preorder(tree.root):
        for child in node.children:
            out.append(f"  n{index[node.id]} -> n{index[child.id]};")
    out.append("}")
    return "\n".join(out) + "\n"


def _preorder(node: Behaviour) -> list[Behaviour]:
    out = [node]
    for child in node.children:
        out.extend(_preorder(child))
    return out


@dataclass
class _Box:
    node: Behaviour
    depth: int
    x: float = 0.0


def svg_tree(tree: BuiltTree, *, kinds: dict[str, str]) -> str:
    """A standalone SVG drawing of the tree (tidy layered layout)."""
    col_w, row_h, box_h, char_w = 180.0, 70.0, 34.0, 6.6
    boxes: list[_Box] = []
    next_leaf = [0.0]

    def place(node: Behaviour, depth: int) -> _Box:
        box = _Box(node, depth)
        boxes.append(box)
        kids = [place(c, depth + 1) for c in node.children]
        if kids:
            box.x = (kids[0].x + kids[-1].x) / 2.0
        else:
            box.x = next_leaf[0]
            next_leaf[0] += 1.0
        box_children[node.id] = kids
        return box

    box_children: dict[object, list[_Box]] = {}
    place(tree.root, 0)
    width = max(1.0, next_leaf[0]) * col_w + 20
    height = (max(b.depth for b in boxes) + 1) * row_h + 20
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
             f'font-family="Helvetica, Arial, sans-serif" font-size="11">',
             f"<title>{escape(tree.tree_id)}</title>"]

    def centre(b: _Box) -> tuple[float, float]:
        return 10 + b.x * col_w + col_w / 2, 10 + b.depth * row_h + box_h / 2

    for b in boxes:
        cx, cy = centre(b)
        for k in box_children[b.node.id]:
            kx, ky = centre(k)
            parts.append(f'<line x1="{cx:.1f}" y1="{cy + box_h / 2:.1f}" x2="{kx:.1f}" y2="{ky - box_h / 2:.1f}" '
                         'stroke="#555"/>')
    for b in boxes:
        origin = tree.origins.get(b.node.id)
        kind = _kind(b.node, origin, kinds)
        label = _label(b.node, origin)
        max_chars = int((col_w - 12) / char_w)
        shown = label if len(label) <= max_chars else label[: max_chars - 1] + "…"
        cx, cy = centre(b)
        w = col_w - 10
        rx = 14 if kind == "Condition" else 4
        parts.append(f'<g><title>{escape(label)}</title><rect x="{cx - w / 2:.1f}" y="{cy - box_h / 2:.1f}" '
                     f'width="{w:.1f}" height="{box_h:.1f}" rx="{rx}" fill="{_COLOURS[kind]}" stroke="#333"/>'
                     f'<text x="{cx:.1f}" y="{cy + 4:.1f}" text-anchor="middle">{escape(shown)}</text></g>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"
