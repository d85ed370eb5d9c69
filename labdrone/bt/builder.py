"""Building a py_trees tree from a read `Document`: nodes, ports, services, SubTrees, conditions.

`build_tree` walks the chosen ``<BehaviorTree>`` and builds every element through the
`NodeRegistry`: explicit (``<Action ID="TakeOff"/>``) and compact (``<TakeOff/>``) forms, port
attributes converted or bound to the blackboard, services injected, pre/post conditions
wrapped, ``<SubTree>`` instances built with their own blackboard scope and port remapping.
Problems are collected over the whole tree and raised together as one `TreeError` whose
``errors`` lists each ``file:line: what is wrong``. With ``stub_unknown`` unknown nodes become
named placeholders (children kept) so trees written for other robots can be checked and drawn.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from py_trees.behaviour import Behaviour

from .blackboard import Blackboard
from .conditions import POST_CONDITIONS, PRE_CONDITIONS, Conditioned, Conditions
from .decorators import SubTree
from .errors import TreeError, closest_names
from .leaves import PlaceholderControl, PlaceholderDecorator, PlaceholderLeaf
from .ports import Binding, PortError, PortSpec, PortValues, check_port_value, parse_binding
from .registry import NodeRegistry, ServiceProvider, Services
from .script import ScriptError, compile_script
from .xmldoc import Document, Element, ModelEntry, check_id, load_document

__all__ = ["Origin", "BuiltTree", "build_tree", "load_tree", "choose_tree"]

EXPLICIT_KINDS = ("Action", "Condition", "Control", "Decorator")
CONDITION_ATTRS = PRE_CONDITIONS + POST_CONDITIONS
_MAX_DEPTH = 200
_FIELD = MappingProxyType({
    "_failureIf": "failure_if", "_successIf": "success_if", "_skipIf": "skip_if", "_while": "while_",
    "_onSuccess": "on_success", "_onFailure": "on_failure", "_onHalted": "on_halted", "_post": "post",
})


@dataclass(frozen=True)
class Origin:
    """Where a built node came from: file, line, node ID (or ``SubTree:ID``), placeholder flag."""

    file: str
    line: int
    node_id: str
    placeholder: bool = False


@dataclass(eq=False)
class BuiltTree:
    """A tree ready to tick.

    Attributes
    ----------
    root : py_trees.behaviour.Behaviour
    tree_id : str
        The ``<BehaviorTree ID>`` that was built.
    blackboard : Blackboard
        Its root scope.
    document : Document
    origins : dict
        ``Behaviour.id`` -> `Origin`, for every node built from an element.
    """

    root: Behaviour
    tree_id: str
    blackboard: Blackboard
    document: Document
    origins: dict[Any, Origin] = field(default_factory=dict)

    @property
    def placeholders(self) -> list[Origin]:
        return [o for o in self.origins.values() if o.placeholder]

    def node_count(self) -> int:
        return sum(1 for _ in self.root.iterate())


def choose_tree(document: Document, tree_id: str | None) -> str:
    """The tree to build: ``tree_id``, else ``main_tree_to_execute``, else the only one."""
    known = sorted(document.trees)
    if tree_id is not None:
        if tree_id not in document.trees:
            raise TreeError(f"no BehaviorTree with ID {tree_id!r}; this file has {', '.join(known)}",
                            file=document.file, line=0)
        return tree_id
    if document.main_tree is not None:
        if document.main_tree not in document.trees:
            raise TreeError(f"main_tree_to_execute={document.main_tree!r} names no BehaviorTree; "
                            f"this file has {', '.join(known)}{closest_names(document.main_tree, known)}",
                            file=document.file, line=1)
        return document.main_tree
    if len(document.top_level_trees) == 1:
        return document.top_level_trees[0]
    if len(document.trees) == 1:
        return known[0]
    raise TreeError(f"several trees ({', '.join(known)}) and no main_tree_to_execute: choose one with --tree ID",
                    file=document.file, line=1)


class _Builder:
    def __init__(self, document: Document, registry: NodeRegistry, services: ServiceProvider, stub_unknown: bool):
        self.doc = document
        self.registry = registry
        self.services = services
        self.stub_unknown = stub_unknown
        self.errors: list[TreeError] = []
        self.origins: dict[Any, Origin] = {}

    # --- helpers ----------------------------------------------------------------------------
    def fail(self, el: Element, message: str) -> None:
        self.errors.append(el.error(message))

    def _conditions(self, el: Element, attrs: dict[str, str]) -> Conditions | None:
        scripts = {}
        for key in CONDITION_ATTRS:
            if key in attrs:
                source = attrs.pop(key)
                try:
                    scripts[key] = compile_script(source)
                except ScriptError as exc:
                    self.fail(el, f"attribute {key}={source!r}: {exc}")
        return Conditions.from_scripts(scripts) if scripts else None

    def _reject_reserved(self, el: Element, attrs: dict[str, str], owner: str) -> None:
        for key in [k for k in attrs if k.startswith("_")]:
            attrs.pop(key)
            known = CONDITION_ATTRS + ("_description", "_autoremap")
            self.fail(el, f"attribute {key!r} is not supported on {owner}{closest_names(key, known)}")

    def _finish(self, node: Behaviour, el: Element, node_id: str, conditions: Conditions | None,
                scope: Blackboard, *, placeholder: bool = False) -> Behaviour:
        self.origins[node.id] = Origin(el.file, el.line, node_id, placeholder)
        if conditions is None:
            return node
        present = [key for key in CONDITION_ATTRS if getattr(conditions, _FIELD[key]) is not None]
        wrapper = Conditioned(f"{node.name} [{' '.join(present)}]", node, conditions=conditions, blackboard=scope)
        self.origins[wrapper.id] = Origin(el.file, el.line, node_id, placeholder)
        return wrapper

    # --- nodes ------------------------------------------------------------------------------
    def node(self, el: Element, scope: Blackboard, stack: tuple[str, ...], depth: int) -> Behaviour:
        if depth > _MAX_DEPTH:
            raise el.error(f"tree nested deeper than {_MAX_DEPTH} levels")
        if el.tag == "SubTree":
            return self.subtree(el, scope, stack, depth)
        attrs = dict(el.attrs)
        declared_kind = None
        if el.tag in EXPLICIT_KINDS:
            declared_kind = el.tag
            node_id = check_id(attrs.pop("ID", None), el, "ID")
        else:
            node_id = el.tag
        name = attrs.pop("name", None) or node_id
        attrs.pop("_description", None)
        conditions = self._conditions(el, attrs)
        decl = self.registry.get(node_id)
        children = [self.node(c, scope, stack, depth + 1) for c in el.children]
        if decl is None:
            return self.unknown(el, node_id, declared_kind, name, attrs, children, conditions, scope)
        self._reject_reserved(el, attrs, f"<{el.tag}>")
        if declared_kind is not None and declared_kind != decl.kind:
            article = "an" if decl.kind[0] in "AEIOU" else "a"
            self.fail(el, f"<{declared_kind} ID={node_id!r}>: {node_id} is registered as {article} {decl.kind}")
        n = len(children)
        if n < decl.min_children or (decl.max_children >= 0 and n > decl.max_children):
            if decl.max_children == decl.min_children:
                expected = f"exactly {decl.min_children}"
            elif decl.max_children < 0:
                expected = f"at least {decl.min_children}"
            else:
                expected = f"{decl.min_children} to {decl.max_children}"
            self.fail(el, f"{decl.kind} {node_id!r} takes {expected} child node(s); got {n}")
            return self._placeholder(el, node_id, decl.kind, name, attrs, children, conditions, scope)
        specs = decl.port_map
        bindings: dict[str, Binding] = {}
        for key, text in attrs.items():
            spec = specs.get(key)
            if spec is None:
                ports = ", ".join(specs) or "none"
                self.fail(el, f"unknown attribute {key!r} of {node_id} (its ports: {ports})"
                              f"{closest_names(key, specs)}")
                continue
            try:
                bindings[key] = parse_binding(spec, text)
            except (PortError, ValueError) as exc:
                self.fail(el, f"{node_id}: {exc}")
        for spec in decl.ports:
            if spec.name in bindings or spec.name in attrs:
                continue
            if spec.has_default:
                bindings[spec.name] = parse_binding(spec, spec.default)
            elif spec.required:
                self.fail(el, f"{node_id} is missing its required port {spec.name!r} ({spec.type}: {spec.description})")
        missing = [s for s in decl.services if self.services.get(s) is None]
        if missing:
            provided = ", ".join(self.services.provided()) or "none"
            self.fail(el, f"{node_id} needs the service(s) {', '.join(missing)}, which this run does not provide "
                          f"(provided: {provided})")
        if len(self.errors):
            return self._placeholder(el, node_id, decl.kind, name, attrs, children, conditions, scope)
        svc = {s: self.services.get(s) for s in decl.services}
        try:
            node = decl.factory(name, children, PortValues(specs, bindings, scope), svc)
        except (ValueError, ScriptError) as exc:
            self.fail(el, f"{node_id}: {exc}")
            return self._placeholder(el, node_id, decl.kind, name, attrs, children, conditions, scope)
        return self._finish(node, el, node_id, conditions, scope)

    def _placeholder(self, el: Element, node_id: str, kind: str, name: str, attrs: dict[str, str],
                     children: list[Behaviour], conditions: Conditions | None, scope: Blackboard) -> Behaviour:
        if kind == "Control" or len(children) > 1:
            node: Behaviour = PlaceholderControl(name, children, node_id=node_id, attributes=attrs)
        elif len(children) == 1:
            node = PlaceholderDecorator(name, children[0], node_id=node_id, attributes=attrs)
        else:
            node = PlaceholderLeaf(name, node_id=node_id, attributes=attrs)
        return self._finish(node, el, node_id, conditions, scope, placeholder=True)

    def unknown(self, el: Element, node_id: str, declared_kind: str | None, name: str, attrs: dict[str, str],
                children: list[Behaviour], conditions: Conditions | None, scope: Blackboard) -> Behaviour:
        model: ModelEntry | None = self.doc.models.get(node_id)
        kind = declared_kind or (model.kind if model is not None else "")
        if not kind and children:  # no model: the shape tells control from decorator
            kind = "Control" if len(children) > 1 else "Decorator"
        if node_id in self.doc.trees:
            self.fail(el, f"{node_id!r} is a BehaviorTree: instantiate it with <SubTree ID=\"{node_id}\"/>")
        elif not self.stub_unknown:
            what = {"Control": "control node", "Decorator": "decorator", "Condition": "condition"}.get(kind, "node")
            self.fail(el, f"unknown {what} {node_id!r}{closest_names(node_id, self.registry.ids())} "
                          "(--stub-unknown makes it a placeholder)")
        elif model is not None:
            allowed = {p.name for p in model.ports}
            for key in attrs:
                if key not in allowed and not key.startswith("_"):
                    self.fail(el, f"attribute {key!r} is not a port of {node_id} in the TreeNodesModel at "
                                  f"{model.file}:{model.line} (its ports: {', '.join(sorted(allowed)) or 'none'})")
        return self._placeholder(el, node_id, kind, name, attrs, children, conditions, scope)

    def subtree(self, el: Element, scope: Blackboard, stack: tuple[str, ...], depth: int) -> Behaviour:
        attrs = dict(el.attrs)
        tree_id = check_id(attrs.pop("ID", None), el, "ID")
        name = attrs.pop("name", None) or tree_id
        attrs.pop("_description", None)
        conditions = self._conditions(el, attrs)
        auto_text = attrs.pop("_autoremap", "false")
        try:
            autoremap = check_port_value(PortSpec("_autoremap", "bool"), auto_text)
        except PortError as exc:
            self.fail(el, f"SubTree {tree_id!r}: {exc}")
            autoremap = False
        self._reject_reserved(el, attrs, "<SubTree>")
        if el.children:
            self.fail(el, f"<SubTree ID={tree_id!r}> takes no child elements; got {len(el.children)}")
        tree = self.doc.trees.get(tree_id)
        if tree is None:
            self.fail(el, f"SubTree ID {tree_id!r} names no BehaviorTree{closest_names(tree_id, self.doc.trees)}")
            return self._placeholder(el, f"SubTree:{tree_id}", "Action", name, attrs, [], conditions, scope)
        if tree_id in stack:
            chain = " -> ".join(stack + (tree_id,))
            self.fail(el, f"SubTree cycle: {chain}")
            return self._placeholder(el, f"SubTree:{tree_id}", "Action", name, attrs, [], conditions, scope)
        model = self.doc.models.get(tree_id)
        if model is not None and model.kind == "SubTree":
            declared = {p.name for p in model.ports}
            for port in attrs:
                if port not in declared:
                    self.fail(el, f"SubTree {tree_id!r} has no port {port!r} in its TreeNodesModel at "
                                  f"{model.file}:{model.line} (its ports: {', '.join(sorted(declared)) or 'none'})"
                                  f"{closest_names(port, declared)}")
        remap: dict[str, str] = {}
        literals: dict[str, str] = {}
        for port, text in attrs.items():
            try:
                Blackboard.check_key(port)
                stripped = text.strip()
                if stripped.startswith("{") and stripped.endswith("}"):
                    key = stripped[1:-1].strip()
                    remap[port] = Blackboard.check_key(port if key == "=" else key)
                else:
                    literals[port] = text
            except ValueError as exc:
                self.fail(el, f"SubTree {tree_id!r} port {port!r}: {exc}")
        child_scope = Blackboard(parent=scope, remap=remap, autoremap=autoremap)
        for port, text in literals.items():
            child_scope.set_local(port, text)
        root = self.node(tree.root, child_scope, stack + (tree_id,), depth + 1)
        node = SubTree(name, root, tree_id=tree_id, blackboard=child_scope)
        return self._finish(node, el, f"SubTree:{tree_id}", conditions, scope)


def build_tree(document: Document, *, registry: NodeRegistry | None = None, services: ServiceProvider | None = None,
               tree_id: str | None = None, stub_unknown: bool = False,
               blackboard: Blackboard | None = None) -> BuiltTree:
    """Build the chosen tree of ``document``.

    Parameters
    ----------
    registry : NodeRegistry, default `NodeRegistry.builtin()` (BT.CPP's built-in nodes only)
    services : Services, default empty (nodes that need a service then fail to build)
    tree_id : str, optional
        Which ``<BehaviorTree>``; see `choose_tree`.
    stub_unknown : bool
        Unknown nodes become placeholders instead of errors.
    blackboard : Blackboard, optional
        Root scope to use (a new one by default).

    Raises
    ------
    TreeError
        The first problem; ``.errors`` holds every problem found.
    """
    registry = registry if registry is not None else NodeRegistry.builtin()
    services = services if services is not None else Services()
    chosen = choose_tree(document, tree_id)
    scope = blackboard if blackboard is not None else Blackboard()
    builder = _Builder(document, registry, services, stub_unknown)
    tree = document.trees[chosen]
    root = builder.node(tree.root, scope, (chosen,), 0)
    if builder.errors:
        ordered = sorted(builder.errors, key=lambda e: (e.file != document.file, e.file, e.line))
        first = ordered[0]
        first.errors = tuple(ordered)
        raise first
    return BuiltTree(root, chosen, scope, document, builder.origins)


def load_tree(path: str | os.PathLike[str], *, registry: NodeRegistry | None = None,
              services: ServiceProvider | None = None, tree_id: str | None = None, stub_unknown: bool = False,
              blackboard: Blackboard | None = None) -> BuiltTree:
    """`load_document` then `build_tree` (same parameters)."""
    return build_tree(load_document(path), registry=registry, services=services, tree_id=tree_id,
                      stub_unknown=stub_unknown, blackboard=blackboard)
