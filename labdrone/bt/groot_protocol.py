"""BehaviorTree.CPP's Groot2 monitoring protocol: messages, the tree as the monitor sees it, statuses.

What goes over the wire (BT.CPP 4 ``loggers/groot2_protocol.h`` and ``groot2_publisher.cpp``,
checked against behaviortreepy's ``Groot2Publisher``): a client sends multipart requests to a
REP socket; the first part is a 6-byte header (protocol uint8 = 2, request type uint8 = an ASCII
letter, request id uint32, little-endian); a reply starts with the request header (protocol set
to 2) followed by the publisher's 16-byte tree UUID, then the payload part, if any. A refused
request is answered with two parts, ``b"error"`` and the reason.

- ``T`` the tree: ``<root BTCPP_format="4">``, one ``<BehaviorTree ID _fullpath>`` per tree
  *instance* (the main tree, then every SubTree instance in the order it is reached, depth
  first), every node with ``name`` and ``_uid``, SubTree nodes with ``ID``, ``_fullpath`` and
  ``_uid``, ports as written plus the defaults, then pre/post conditions; a TreeNodesModel.
  uids count from 1 in depth-first order through the expanded tree. ``_fullpath`` of a SubTree
  instance is its parent's path + ``/`` + its name, or ``ID::uid`` when unnamed.
- ``S`` the statuses: 3 bytes a node (uid uint16 little-endian, status uint8), nodes grouped by
  tree instance in the ``T`` order. Status codes are BT.CPP's ``NodeStatus``: IDLE 0, RUNNING 1,
  SUCCESS 2, FAILURE 3, SKIPPED 4; a node that went back to IDLE after having run shows
  10 + what it was (12: idle, last SUCCESS).
- ``B`` blackboards: the second part names tree instances (``;``-separated: the main tree by its
  ID, the others by ``_fullpath``); the reply is a MessagePack map name -> {key: value}.
- ``r`` ``start``/``stop`` recording (the start reply carries the start time in µs), ``t`` the
  transitions since the last ``t``: 9 bytes each (µs since the start, 6 bytes; uid uint16;
  status uint8), at most 1000 kept.
- Hooks (breakpoints, node replacement): ``I`` insert, ``R`` remove, ``U`` unlock, ``D`` dump
  (a JSON list), ``A`` remove all, ``X`` disable all; ``N`` is the publisher's own notification
  of a reached breakpoint on the PUB socket (port + 1), not a request.

Here, on py_trees: `monitored_tree` walks a `BuiltTree` beside the document it was built from
(one BT.CPP node per XML element: a node with pre/post conditions and its `Conditioned` wrapper
are one node, seen through the wrapper), `StatusProbe` takes the statuses of those nodes after a
tick at C speed (it runs in the tick), and `StatusBook` turns the probes into the ``S`` buffer
and the ``t`` transitions (it runs beside the server). Status codes follow `outcome`: py_trees'
RUNNING/SUCCESS/FAILURE as such, INVALID as IDLE, INVALID with the skipped mark as SKIPPED.
BT.CPP's own publisher never reports 4 (a skipped node keeps its IDLE status there); reporting
the skip is the one intended difference (docs/bt_mapping.md, "The Groot2 monitor").
"""

from __future__ import annotations

import enum
import numbers
import struct
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import repeat
from operator import attrgetter
from types import MappingProxyType
from typing import Any, ClassVar, Final

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .blackboard import Blackboard
from .builder import BuiltTree
from .conditions import POST_CONDITIONS, PRE_CONDITIONS, Conditioned
from .decorators import SubTree
from .groot import BTCPP_TYPE_NAMES
from .registry import NodeRegistry
from .xmldoc import Element

__all__ = [
    "PROTOCOL_ID", "DEFAULT_PORT", "UUID_SIZE", "MAX_TRANSITIONS", "IDLE_AFTER", "RequestType", "Code",
    "ProtocolError", "RequestHeader", "reply_header", "error_reply", "MonitoredTree", "monitored_tree",
    "status_code", "Probe", "StatusProbe", "StatusBook", "decode_status_buffer", "decode_transitions",
    "blackboard_dump", "msgpack_pack",
]

PROTOCOL_ID: Final = 2
DEFAULT_PORT: Final = 1667
UUID_SIZE: Final = 16
#: BT.CPP keeps at most this many recorded transitions between two ``t`` requests.
MAX_TRANSITIONS: Final = 1000
IDLE_AFTER: Final = 10  # an IDLE node that has run shows 10 + its previous status

_HEADER = struct.Struct("<BBI")
_STATUS = struct.Struct("<HB")
_TRANSITION_SIZE = 9
_US_LIMIT = 1 << 48  # the transition timestamp has 6 bytes


class RequestType(enum.IntEnum):
    """``BT::Monitor::RequestType``: the request's ASCII letter."""

    FULLTREE = ord("T")
    STATUS = ord("S")
    BLACKBOARD = ord("B")
    HOOK_INSERT = ord("I")
    HOOK_REMOVE = ord("R")
    BREAKPOINT_REACHED = ord("N")
    BREAKPOINT_UNLOCK = ord("U")
    HOOKS_DUMP = ord("D")
    REMOVE_ALL_HOOKS = ord("A")
    DISABLE_ALL_HOOKS = ord("X")
    TOGGLE_RECORDING = ord("r")
    GET_TRANSITIONS = ord("t")


class Code(enum.IntEnum):
    """``BT::NodeStatus`` as the status buffer carries it."""

    IDLE = 0
    RUNNING = 1
    SUCCESS = 2
    FAILURE = 3
    SKIPPED = 4


class ProtocolError(ValueError):
    """A message that does not follow the Groot2 protocol."""


@dataclass(frozen=True)
class RequestHeader:
    """The 6-byte request header: protocol, request type (an int, ``ord`` of its letter), request id."""

    protocol: int
    request_type: int
    request_id: int

    SIZE: ClassVar[int] = _HEADER.size

    @classmethod
    def decode(cls, data: bytes) -> RequestHeader:
        """Read a header; ProtocolError unless ``data`` is exactly 6 bytes (BT.CPP: "wrong request header")."""
        if len(data) != _HEADER.size:
            raise ProtocolError(f"wrong request header: expected {_HEADER.size} bytes; got {len(data)}")
        return cls(*_HEADER.unpack(data))

    def encode(self) -> bytes:
        return _HEADER.pack(self.protocol, self.request_type, self.request_id)


def reply_header(request: RequestHeader, tree_uuid: bytes) -> bytes:
    """The reply's first part: the request header with protocol 2, then the 16-byte tree UUID."""
    if len(tree_uuid) != UUID_SIZE:
        raise ValueError(f"tree UUID must be {UUID_SIZE} bytes; got {len(tree_uuid)}")
    return _HEADER.pack(PROTOCOL_ID, request.request_type, request.request_id) + tree_uuid


def error_reply(message: str) -> list[bytes]:
    """A refusal, as BT.CPP sends it: ``[b"error", message]`` (no header)."""
    return [b"error", message.encode("utf-8")]


# --- the tree as the monitor sees it -----------------------------------------------------------

@dataclass(frozen=True, eq=False)
class MonitoredTree:
    """A `BuiltTree` numbered as BT.CPP numbers it.

    Attributes
    ----------
    xml : str
        The ``T`` reply: the tree with ``_uid`` and ``_fullpath``, and a TreeNodesModel.
    nodes : tuple of Behaviour
        One node per XML element in status-buffer order (grouped by tree instance); for an
        element with pre/post conditions, its `Conditioned` wrapper.
    uids : tuple of int
        The uid of each of ``nodes``.
    scopes : mapping
        Tree instance name (the main tree's ID, else its ``_fullpath``) -> its `Blackboard`.
    """

    xml: str
    nodes: tuple[Behaviour, ...]
    uids: tuple[int, ...]
    scopes: Mapping[str, Blackboard]


_RESERVED = frozenset(("ID", "name", "_description", "_autoremap") + PRE_CONDITIONS + POST_CONDITIONS)
_PORT_TAGS = MappingProxyType({"input": "input_port", "output": "output_port", "inout": "inout_port"})
_EXPLICIT = ("Action", "Condition", "Control", "Decorator")


@dataclass
class _Instance:
    """One tree instance while numbering: its XML element and its nodes in order."""

    name: str
    element: ET.Element
    entries: list[tuple[int, Behaviour]]
    scope: Blackboard | None


class _Numbering:
    def __init__(self, built: BuiltTree, registry: NodeRegistry | None):
        self.built = built
        self.registry = registry
        self.next_uid = 1
        self.instances: list[_Instance] = []
        self.used_ids: set[str] = set()

    def _unwrap(self, node: Behaviour) -> Behaviour:
        """The node built for the element under a `Conditioned` wrapper of the same element."""
        if isinstance(node, Conditioned):
            origins = self.built.origins
            inner = node.decorated
            if origins.get(node.id) == origins.get(inner.id):
                return inner
        return node

    def element(self, el: Element, node: Behaviour, instance: _Instance, prefix: str) -> ET.Element:
        uid = self.next_uid
        self.next_uid += 1
        instance.entries.append((uid, node))
        inner = self._unwrap(node)
        conditions = {k: el.attrs[k] for k in PRE_CONDITIONS + POST_CONDITIONS if k in el.attrs}
        if el.tag == "SubTree":
            return self._subtree(el, inner, uid, conditions, prefix)
        node_id = el.attrs.get("ID", el.tag) if el.tag in _EXPLICIT else el.tag
        self.used_ids.add(node_id)
        attrs = {"name": el.attrs.get("name") or node_id, "_uid": str(uid)}
        attrs.update((k, v) for k, v in el.attrs.items() if k not in _RESERVED)
        decl = self.registry.get(node_id) if self.registry is not None else None
        if decl is not None:
            attrs.update((p.name, str(p.default)) for p in decl.ports if p.has_default and p.name not in attrs)
        attrs.update(conditions)
        out = ET.Element(node_id, attrs)
        if len(el.children) != len(inner.children):
            raise ValueError(f"{el.file}:{el.line}: {node_id} has {len(el.children)} child elements but its "
                             f"py_trees node {inner.name!r} has {len(inner.children)} children")
        for child_el, child in zip(el.children, inner.children):
            out.append(self.element(child_el, child, instance, prefix))
        return out

    def _subtree(self, el: Element, node: Behaviour, uid: int, conditions: dict[str, str],
                 prefix: str) -> ET.Element:
        tree_id = el.attrs["ID"]
        name = el.attrs.get("name")
        fullpath = prefix + (name if name else f"{tree_id}::{uid}")
        attrs = {"ID": tree_id, "_fullpath": fullpath, "_uid": str(uid)}
        attrs.update((k, v) for k, v in el.attrs.items() if k not in _RESERVED)
        attrs.update(conditions)
        if not isinstance(node, SubTree):
            raise ValueError(f"{el.file}:{el.line}: SubTree {tree_id!r} was not built as a SubTree node")
        tree_el = ET.Element("BehaviorTree", {"ID": tree_id, "_fullpath": fullpath})
        instance = _Instance(fullpath, tree_el, [], node.blackboard)
        self.instances.append(instance)  # BT.CPP lists a tree instance before the ones it contains
        tree_el.append(self.element(self.built.document.trees[tree_id].root, node.decorated, instance,
                                    fullpath + "/"))
        return ET.Element("SubTree", attrs)

    def models(self) -> ET.Element:
        model = ET.Element("TreeNodesModel")
        if self.registry is None:
            return model
        for node_id in sorted(self.used_ids):
            decl = self.registry.get(node_id)
            if decl is not None:
                entry = ET.SubElement(model, decl.kind, {"ID": node_id})
                for port in decl.ports:
                    attrs = {"name": port.name, "type": BTCPP_TYPE_NAMES[port.type]}
                    if port.has_default:
                        attrs["default"] = str(port.default)
                    ET.SubElement(entry, _PORT_TAGS[port.direction], attrs).text = port.description or None
                continue
            declared = self.built.document.models.get(node_id)  # a placeholder the file's model describes
            if declared is not None and declared.kind != "SubTree":
                entry = ET.SubElement(model, declared.kind, {"ID": node_id})
                for mport in declared.ports:
                    attrs = {"name": mport.name, "type": mport.type_name}
                    if mport.default is not None:
                        attrs["default"] = mport.default
                    ET.SubElement(entry, _PORT_TAGS[mport.direction], attrs).text = mport.description or None
        subtree = ET.SubElement(model, "SubTree", {"ID": "SubTree"})
        ET.SubElement(subtree, "input_port", {"name": "_autoremap", "type": "bool", "default": "false"}).text = (
            "If true, all the ports with the same name will be remapped")
        return model


def monitored_tree(built: BuiltTree, *, registry: NodeRegistry | None = None) -> MonitoredTree:
    """Number ``built`` as BT.CPP does and write its ``T`` reply.

    Parameters
    ----------
    built : BuiltTree
    registry : NodeRegistry, optional
        The registry it was built with: adds the default values of unwritten ports (BT.CPP
        writes them) and the TreeNodesModel of the node IDs used (Groot2 reads the kinds there;
        placeholders of unknown nodes as the document's own TreeNodesModel declares them).

    Raises
    ------
    ValueError
        When the py_trees tree does not mirror the document element by element (a node factory
        that added or dropped children).
    """
    numbering = _Numbering(built, registry)
    main_el = ET.Element("BehaviorTree", {"ID": built.tree_id, "_fullpath": ""})
    main = _Instance(built.tree_id, main_el, [], built.blackboard)
    numbering.instances.append(main)
    main_el.append(numbering.element(built.document.trees[built.tree_id].root, built.root, main, ""))
    root = ET.Element("root", {"BTCPP_format": "4"})
    root.extend(instance.element for instance in numbering.instances)
    root.append(numbering.models())
    ET.indent(root, space="    ")
    entries = [entry for instance in numbering.instances for entry in instance.entries]
    scopes = {i.name: i.scope for i in numbering.instances if i.scope is not None}
    return MonitoredTree(ET.tostring(root, encoding="unicode"), tuple(n for _, n in entries),
                         tuple(u for u, _ in entries), MappingProxyType(scopes))


# --- statuses ----------------------------------------------------------------------------------

_CODES = MappingProxyType({Status.RUNNING: Code.RUNNING, Status.SUCCESS: Code.SUCCESS,
                           Status.FAILURE: Code.FAILURE, Status.INVALID: Code.IDLE})


def status_code(status: Status, skipped: Any) -> Code:
    """BT.CPP's code of a node's `outcome`: INVALID with the skipped mark is SKIPPED, INVALID is IDLE."""
    if status is Status.INVALID and skipped:
        return Code.SKIPPED
    return _CODES[status]


#: What `StatusProbe.capture` hands over: every node's status, and the skipped marks of the nodes
#: that have children (at those positions): only controls, decorators and the conditions wrapper
#: are ever skipped (`labdrone.bt.skipping`: a leaf returns a py_trees status).
Probe = tuple[tuple[Status, ...], tuple[int, ...], tuple[Any, ...]]


class StatusProbe:
    """Takes the statuses of a tree's nodes after a tick; cheap enough to run in every tick.

    `capture` reads ``status`` of every node and the skipped mark of every node with children
    with ``map`` over C callables (well under 0.1 µs a node; calling `outcome` per node costs
    several times that) and returns them only when something changed since the last capture: an
    unchanged tick hands nothing over. The mark is read as `outcome` reads it (absent means not
    skipped); `status_code` applies `outcome`'s rule to the pair.
    """

    _status = attrgetter("status")

    def __init__(self, nodes: Iterable[Behaviour]):
        self.nodes = tuple(nodes)
        self.marked = tuple(i for i, n in enumerate(self.nodes) if n.children)
        self._dicts = tuple(vars(self.nodes[i]) for i in self.marked)  # the mark is absent until set
        self._last: tuple[tuple[Status, ...], tuple[Any, ...]] | None = None

    def capture(self) -> Probe | None:
        """(statuses, positions of the marks, skipped marks), or None when nothing changed."""
        now = (tuple(map(self._status, self.nodes)), tuple(map(dict.get, self._dicts, repeat("skipped"))))
        if now == self._last:
            return None
        self._last = now
        return now[0], self.marked, now[1]


class StatusBook:
    """The ``S`` buffer and the ``t`` transitions, from the probes of successive ticks.

    Not thread-safe: one thread (the server's) applies probes and reads the results.

    Parameters
    ----------
    uids : sequence of int
        Node uids in status-buffer order (`MonitoredTree.uids`).
    """

    def __init__(self, uids: Iterable[int]):
        self.uids = tuple(uids)
        self._buffer = bytearray(b"".join(_STATUS.pack(uid, Code.IDLE) for uid in self.uids))
        self._codes = [Code.IDLE] * len(self.uids)
        self._transitions: deque[bytes] = deque(maxlen=MAX_TRANSITIONS)
        self._t_start: float | None = None

    @property
    def recording(self) -> bool:
        return self._t_start is not None

    def buffer(self) -> bytes:
        """The ``S`` payload."""
        return bytes(self._buffer)

    def apply(self, t: float, probe: Probe) -> int:
        """Take one probe (clock time ``t``, s); returns how many nodes changed status."""
        statuses, marked, marks = probe
        if len(statuses) != len(self._codes):
            raise ValueError(f"probe of {len(statuses)} nodes for a tree of {len(self._codes)}")
        skipped: list[Any] = [None] * len(statuses)
        for i, mark in zip(marked, marks):
            skipped[i] = mark
        changed = 0
        codes = self._codes
        for i, (status, mark) in enumerate(zip(statuses, skipped)):
            code = status_code(status, mark)
            previous = codes[i]
            if code == previous:
                continue
            codes[i] = code
            changed += 1
            self._buffer[3 * i + 2] = IDLE_AFTER + previous if code == Code.IDLE else code
            if self._t_start is not None:
                us = min(max(round((t - self._t_start) * 1e6), 0), _US_LIMIT - 1)
                self._transitions.append(us.to_bytes(6, "little") + _STATUS.pack(self.uids[i], code))
        return changed

    def start_recording(self, t: float) -> int:
        """Start recording transitions at clock time ``t`` (s); returns ``t`` in µs (the ``r`` reply)."""
        self._t_start = t
        self._transitions.clear()
        return round(t * 1e6)

    def stop_recording(self) -> None:
        self._t_start = None

    def take_transitions(self) -> bytes:
        """The ``t`` payload: the transitions recorded since the last call, oldest first."""
        out = b"".join(self._transitions)
        self._transitions.clear()
        return out


def decode_status_buffer(data: bytes) -> list[tuple[int, int]]:
    """``S`` payload -> [(uid, status byte)]; ProtocolError unless a whole number of 3-byte records."""
    if len(data) % _STATUS.size:
        raise ProtocolError(f"status buffer of {len(data)} bytes is not a whole number of 3-byte records")
    return [_STATUS.unpack_from(data, i) for i in range(0, len(data), _STATUS.size)]


def decode_transitions(data: bytes) -> list[tuple[int, int, int]]:
    """``t`` payload -> [(µs since the recording started, uid, status)]."""
    if len(data) % _TRANSITION_SIZE:
        raise ProtocolError(f"transitions buffer of {len(data)} bytes is not a whole number of 9-byte records")
    return [(int.from_bytes(data[i:i + 6], "little"), *_STATUS.unpack_from(data, i + 6))
            for i in range(0, len(data), _TRANSITION_SIZE)]


# --- blackboards -------------------------------------------------------------------------------

def blackboard_dump(names: str, scopes: Mapping[str, Blackboard]) -> bytes:
    """The ``B`` payload: MessagePack of {name: {key: value}} for the ``;``-separated ``names``.

    As BT.CPP: unknown names are left out, a scope without entries is nil, and no name at all
    gives nil. Values that MessagePack cannot carry are sent as their ``str``.
    """
    out: dict[str, Any] = {}
    for name in filter(None, names.split(";")):
        scope = scopes.get(name)
        if scope is not None:
            entries = scope.snapshot()
            out[name] = {k: _plain(v) for k, v in entries.items()} or None
    return msgpack_pack(out or None)


def _plain(value: Any) -> Any:
    if value is None or isinstance(value, (bool, str, bytes)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, (list, tuple)) and len(value) <= 64:
        return [_plain(v) for v in value]
    if isinstance(value, dict) and len(value) <= 64:
        return {str(k): _plain(v) for k, v in value.items()}
    text = str(value)
    return text if len(text) <= 200 else text[:199] + "…"


def msgpack_pack(value: Any) -> bytes:
    """MessagePack of None, bool, int (64-bit), float, str, bytes, list/tuple and dict with str keys."""
    out = bytearray()
    _pack(value, out)
    return bytes(out)


def _pack(value: Any, out: bytearray) -> None:
    if value is None:
        out.append(0xC0)
    elif value is True or value is False:
        out.append(0xC3 if value else 0xC2)
    elif isinstance(value, int):
        if 0 <= value < 0x80:
            out.append(value)
        elif -32 <= value < 0:
            out.append(value & 0xFF)
        elif 0 <= value < 1 << 64:
            out += struct.pack(">BQ", 0xCF, value)
        elif -(1 << 63) <= value < 0:
            out += struct.pack(">Bq", 0xD3, value)
        else:
            _pack(str(value), out)
    elif isinstance(value, float):
        out += struct.pack(">Bd", 0xCB, value)
    elif isinstance(value, str):
        data = value.encode("utf-8")
        n = len(data)
        if n < 32:
            out.append(0xA0 | n)
        elif n < 1 << 8:
            out += struct.pack(">BB", 0xD9, n)
        elif n < 1 << 16:
            out += struct.pack(">BH", 0xDA, n)
        else:
            out += struct.pack(">BI", 0xDB, n)
        out += data
    elif isinstance(value, (bytes, bytearray)):
        n = len(value)
        out += struct.pack(">BB", 0xC4, n) if n < 1 << 8 else (
            struct.pack(">BH", 0xC5, n) if n < 1 << 16 else struct.pack(">BI", 0xC6, n))
        out += value
    elif isinstance(value, (list, tuple)):
        n = len(value)
        out += bytes((0x90 | n,)) if n < 16 else (struct.pack(">BH", 0xDC, n) if n < 1 << 16 else
                                                 struct.pack(">BI", 0xDD, n))
        for item in value:
            _pack(item, out)
    elif isinstance(value, dict):
        n = len(value)
        out += bytes((0x80 | n,)) if n < 16 else (struct.pack(">BH", 0xDE, n) if n < 1 << 16 else
                                                 struct.pack(">BI", 0xDF, n))
        for key, item in value.items():
            _pack(str(key), out)
            _pack(item, out)
    else:
        raise TypeError(f"msgpack_pack: cannot pack {type(value).__name__}")
