"""Reading BehaviorTree.CPP v4 files: XML with line numbers, includes, trees and node models.

`load_document` parses a file and everything it includes (``<include path>`` relative to the
including file) into a `Document`: the ``<BehaviorTree>`` definitions by ID, the
``<TreeNodesModel>`` entries by ID, and ``main_tree_to_execute``. Every element keeps its file
and line, so each later error reads ``file:line: what is wrong``. The XML is read with expat
directly (``xml.etree`` does not keep line numbers); DOCTYPE and entity declarations are refused,
which also rules out entity-expansion bombs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from xml.parsers import expat

from .errors import TreeError

__all__ = ["Element", "ModelPort", "ModelEntry", "TreeDef", "Document", "parse_xml", "load_document",
           "FORBIDDEN_ID_CHARS"]

FORBIDDEN_ID_CHARS = " ./:<>&\"'*?|\\"
MODEL_KINDS = ("Action", "Condition", "Control", "Decorator", "SubTree")


@dataclass(eq=False)
class Element:
    """One XML element: tag, attributes (document order), children, text, and where it is."""

    tag: str
    attrs: dict[str, str]
    file: str
    line: int
    children: list["Element"] = field(default_factory=list)
    text: str = ""

    def error(self, message: str) -> TreeError:
        return TreeError(message, file=self.file, line=self.line)


def parse_xml(data: bytes | str, *, file: str) -> Element:
    """Parse one XML text into an `Element` tree; raises TreeError with the line of a syntax error."""
    parser = expat.ParserCreate()
    stack: list[Element] = []
    result: list[Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        el = Element(tag, dict(attrs), file, parser.CurrentLineNumber)
        if stack:
            stack[-1].children.append(el)
        else:
            result.append(el)
        stack.append(el)

    def end(tag: str) -> None:
        stack.pop()

    def chars(text: str) -> None:
        if stack:
            stack[-1].text += text

    def refuse_doctype(*_: object) -> None:
        raise TreeError("DOCTYPE declarations are not allowed in tree files", file=file,
                        line=parser.CurrentLineNumber)

    def refuse_entity(*_: object) -> None:
        raise TreeError("entity declarations are not allowed in tree files", file=file,
                        line=parser.CurrentLineNumber)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    parser.StartDoctypeDeclHandler = refuse_doctype
    parser.EntityDeclHandler = refuse_entity
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise TreeError(f"XML syntax error: {expat.ErrorString(exc.code)} (column {exc.offset + 1})",
                        file=file, line=exc.lineno) from None
    except LookupError as exc:  # an XML declaration naming an encoding Python does not know
        raise TreeError(f"XML declaration: {exc}", file=file, line=1) from None
    except RecursionError:
        raise TreeError("XML nested too deeply", file=file, line=parser.CurrentLineNumber) from None
    if not result:
        raise TreeError("no XML element found", file=file, line=1)
    return result[0]


@dataclass(frozen=True)
class ModelPort:
    """A port of a `ModelEntry`: direction ("input", "output", "inout"), BT.CPP type name, default."""

    name: str
    direction: str
    type_name: str
    default: str | None
    description: str


@dataclass(frozen=True)
class ModelEntry:
    """One node of a ``<TreeNodesModel>``: what another project declared for a node ID."""

    node_id: str
    kind: str
    ports: tuple[ModelPort, ...]
    file: str
    line: int


@dataclass(frozen=True, eq=False)
class TreeDef:
    """One ``<BehaviorTree ID>``: its single root element."""

    tree_id: str
    root: Element
    file: str
    line: int


@dataclass(eq=False)
class Document:
    """A tree file and its includes, read."""

    file: str
    trees: dict[str, TreeDef] = field(default_factory=dict)
    models: dict[str, ModelEntry] = field(default_factory=dict)
    main_tree: str | None = None
    top_level_trees: tuple[str, ...] = ()
    warnings: list[str] = field(default_factory=list)


def check_id(value: str | None, el: Element, what: str) -> str:
    """Validate a tree or node ID attribute (non-empty, none of BT.CPP's forbidden characters)."""
    if value is None or not value.strip():
        raise el.error(f"<{el.tag}> needs a non-empty {what}")
    bad = sorted({c for c in value if c in FORBIDDEN_ID_CHARS})
    if bad:
        raise el.error(f"{what} {value!r} contains forbidden characters {''.join(bad)!r}")
    return value


def _read_model(el: Element, doc: Document) -> None:
    for entry in el.children:
        if entry.tag not in MODEL_KINDS:
            raise entry.error(f"unexpected <{entry.tag}> in <TreeNodesModel>; expected one of {', '.join(MODEL_KINDS)}")
        node_id = check_id(entry.attrs.get("ID"), entry, "ID")
        ports = []
        for port in entry.children:
            direction = {"input_port": "input", "output_port": "output", "inout_port": "inout"}.get(port.tag)
            if direction is None:
                raise port.error(f"unexpected <{port.tag}> in the model of {node_id!r}; "
                                 "expected input_port, output_port or inout_port")
            name = port.attrs.get("name")
            if not name:
                raise port.error(f"<{port.tag}> in the model of {node_id!r} needs a name")
            ports.append(ModelPort(name, direction, port.attrs.get("type", ""), port.attrs.get("default"),
                                   port.text.strip()))
        if node_id not in doc.models:  # the first declaration wins, as files are read in include order
            doc.models[node_id] = ModelEntry(node_id, entry.tag, tuple(ports), entry.file, entry.line)


def _read_file(path: str, doc: Document, stack: tuple[str, ...], *, include_el: Element | None) -> None:
    real = os.path.realpath(path)
    if real in stack and include_el is not None:  # the top file has an empty stack
        chain = " -> ".join(os.path.basename(p) for p in stack + (real,))
        raise include_el.error(f"include cycle: {chain}")
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        if include_el is not None:
            raise include_el.error(f"cannot read included file {path!r}: {exc.strerror}") from None
        raise TreeError(f"cannot read tree file: {exc.strerror}", file=path, line=0) from None
    root = parse_xml(data, file=path)
    if root.tag != "root":
        raise root.error(f"the document element must be <root>; got <{root.tag}>")
    fmt = root.attrs.get("BTCPP_format")
    if fmt is None:
        doc.warnings.append(f"{path}:{root.line}: <root> has no BTCPP_format attribute; read as format 4")
    elif fmt.strip() != "4":
        raise root.error(f"BTCPP_format={fmt!r} is not supported; only format 4 is "
                         "(BT.CPP ships a v3-to-v4 converter)")
    unknown = sorted(set(root.attrs) - {"BTCPP_format", "main_tree_to_execute"})
    if unknown:
        raise root.error(f"unknown attribute(s) of <root>: {', '.join(unknown)}; "
                         "expected BTCPP_format, main_tree_to_execute")
    if include_el is None:
        doc.main_tree = root.attrs.get("main_tree_to_execute") or None
    models_seen = False
    here: list[str] = []
    base = os.path.dirname(path)
    for el in root.children:
        if el.tag == "BehaviorTree":
            tree_id = check_id(el.attrs.get("ID"), el, "ID")
            if tree_id in doc.trees:
                first = doc.trees[tree_id]
                raise el.error(f"duplicate BehaviorTree ID {tree_id!r} (first defined at {first.file}:{first.line})")
            if len(el.children) != 1:
                raise el.error(f"BehaviorTree {tree_id!r} must have exactly one child node; "
                               f"got {len(el.children)}")
            extra = sorted(set(el.attrs) - {"ID", "_description"})
            if extra:
                raise el.error(f"unknown attribute(s) of <BehaviorTree>: {', '.join(extra)}")
            doc.trees[tree_id] = TreeDef(tree_id, el.children[0], path, el.line)
            here.append(tree_id)
        elif el.tag == "include":
            if "ros_pkg" in el.attrs:
                raise el.error("<include ros_pkg=...> needs ROS package lookup, which LabDrone does not do; "
                               "use a path relative to this file")
            inc = el.attrs.get("path")
            if not inc:
                raise el.error("<include> needs a path attribute")
            target = inc if os.path.isabs(inc) else os.path.join(base, inc)
            _read_file(target, doc, stack + (real,), include_el=el)
        elif el.tag == "TreeNodesModel":
            if models_seen:
                raise el.error("a file may hold only one <TreeNodesModel>")
            models_seen = True
            _read_model(el, doc)
        else:
            raise el.error(f"unexpected <{el.tag}> under <root>; expected BehaviorTree, include or TreeNodesModel")
    if include_el is None:
        doc.top_level_trees = tuple(here)


def load_document(path: str | os.PathLike[str]) -> Document:
    """Read ``path`` and its includes.

    Raises
    ------
    TreeError
        For a missing or unreadable file, an XML syntax error, a missing include, an include
        cycle, a duplicate tree ID, or a malformed ``<root>``/``<BehaviorTree>``/model.
    """
    path = os.fspath(path)
    doc = Document(file=path)
    _read_file(path, doc, (), include_el=None)
    if not doc.trees:
        raise TreeError("no <BehaviorTree> in this file or its includes", file=path, line=1)
    return doc
