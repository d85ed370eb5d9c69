"""Typed ports of tree nodes: declaration, conversion of XML strings, bindings to the blackboard.

A node declares its ports once (`PortSpec`); the executive converts the XML attribute of each port
when the tree is built (a literal) or binds it to a blackboard entry (``{key}``, ``{@key}``,
``{=}``), and the node reads them through `PortValues` while it runs. Values read from the
blackboard are converted the same way when they are strings (BehaviorTree.CPP's
``convertFromString`` rule), so ``SetBlackboard value="2.5"`` feeds a float port.

Port types (``PortSpec.type``):

========== ========================================== ==========================================
type       XML literal                                value handed to the node
========== ========================================== ==========================================
float      ``1.5``, ``-2e-3`` (finite)                 float
int        ``3``, ``-1``                               int
bool       ``true``/``false``/``1``/``0`` (any case)    bool
str        anything                                   str
enum       one of ``PortSpec.choices``                 str
duration   ``2.5`` or ``2.5s`` or ``250ms`` (>= 0)     float, seconds
msec       ``250`` (BT.CPP's integer milliseconds)     float, seconds
any        anything (kept as str when literal)         whatever the blackboard holds
========== ========================================== ==========================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .blackboard import Blackboard

__all__ = [
    "PORT_TYPES",
    "NO_DEFAULT",
    "PortError",
    "PortSpec",
    "Literal",
    "Ref",
    "Binding",
    "PortValues",
    "check_port_value",
    "parse_binding",
]

PORT_TYPES: tuple[str, ...] = ("float", "int", "bool", "str", "enum", "duration", "msec", "any")


class _NoDefault:
    """Sentinel type: the port has no default value."""

    def __repr__(self) -> str:
        return "NO_DEFAULT"


NO_DEFAULT: Any = _NoDefault()


class PortError(ValueError):
    """A port value that cannot be converted, or a port read that finds nothing."""


@dataclass(frozen=True)
class PortSpec:
    """Declaration of one port of a node.

    Attributes
    ----------
    name : str
        Port (XML attribute) name.
    type : str
        One of `PORT_TYPES`.
    direction : str
        "input", "output" or "inout".
    default : object
        Default as an XML string (converted like an attribute), or `NO_DEFAULT`.
    required : bool
        A required port without a default must be given in the XML.
    description : str
        One line, shown by ``labdrone nodes`` and in Groot2's palette.
    choices : tuple of str
        Allowed values of an "enum" port.
    minimum, maximum : float or None
        Inclusive bounds of a numeric port (float, int, duration, msec: in seconds for the last
        two), checked for literals when the tree is built and for blackboard values when read.
    """

    name: str
    type: str = "str"
    direction: str = "input"
    default: Any = NO_DEFAULT
    required: bool = True
    description: str = ""
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None

    def __post_init__(self) -> None:
        if self.type not in PORT_TYPES:
            raise ValueError(f"PortSpec {self.name!r}: type must be one of {PORT_TYPES}; got {self.type!r}")
        if self.direction not in ("input", "output", "inout"):
            raise ValueError(
                f"PortSpec {self.name!r}: direction must be input, output or inout; got {self.direction!r}")
        if self.type == "enum" and not self.choices:
            raise ValueError(f"PortSpec {self.name!r}: an enum port needs choices")
        if (self.minimum is not None or self.maximum is not None) and self.type not in _NUMERIC:
            raise ValueError(f"PortSpec {self.name!r}: bounds need a numeric type {_NUMERIC}; got {self.type!r}")
        if self.default is not NO_DEFAULT:
            check_port_value(self, self.default)  # a bad default is a programming error, found at import

    @property
    def has_default(self) -> bool:
        return self.default is not NO_DEFAULT


_NUMERIC = ("float", "int", "duration", "msec")
_TRUE = frozenset(("true", "1"))
_FALSE = frozenset(("false", "0"))


def _check_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("not finite")
    return value


def _check_duration(text: str) -> float:
    s = text.strip().lower()
    scale = 1.0
    if s.endswith("ms"):
        s, scale = s[:-2], 1e-3
    elif s.endswith("s"):
        s = s[:-1]
    value = _check_float(s) * scale
    if value < 0.0:
        raise ValueError("negative")
    return value


def check_port_value(spec: PortSpec, value: Any) -> Any:
    """Convert ``value`` (an XML string, or what the blackboard holds) to the port's type and
    check its bounds.

    Raises
    ------
    PortError
        Naming the port, the expected type or range and the value that came.
    """
    converted = _convert(spec, value)
    if spec.minimum is not None or spec.maximum is not None:
        low = -math.inf if spec.minimum is None else spec.minimum
        high = math.inf if spec.maximum is None else spec.maximum
        if not low <= converted <= high:
            raise PortError(f"port '{spec.name}' expects a value in [{_fmt(low)}, {_fmt(high)}]; got {value!r}")
    return converted


def _fmt(bound: float) -> str:
    return f"{bound:g}"


def _convert(spec: PortSpec, value: Any) -> Any:
    kind = spec.type
    try:
        if kind == "any":
            return value
        if kind == "str":
            if isinstance(value, str):
                return value
            raise ValueError
        if isinstance(value, str):
            text = value.strip()
            if kind == "float":
                return _check_float(text)
            if kind == "int":
                return int(text, 10)
            if kind == "bool":
                low = text.lower()
                if low in _TRUE:
                    return True
                if low in _FALSE:
                    return False
                raise ValueError
            if kind == "enum":
                if text in spec.choices:
                    return text
                raise ValueError
            if kind == "duration":
                return _check_duration(text)
            if kind == "msec":
                ms = int(text, 10)
                if ms < 0:
                    raise ValueError
                return ms * 1e-3
        else:
            if isinstance(value, bool):
                if kind == "bool":
                    return value
                raise ValueError
            if kind in ("float", "duration") and isinstance(value, (int, float)) and math.isfinite(value):
                if kind == "duration" and value < 0:
                    raise ValueError
                return float(value)
            if kind == "int" and isinstance(value, int):
                return value
            if kind == "int" and isinstance(value, float) and value.is_integer():
                return int(value)
            if kind == "msec" and isinstance(value, (int, float)) and math.isfinite(value) and value >= 0:
                return float(value) * 1e-3
        raise ValueError
    except (ValueError, OverflowError):
        expected = {
            "float": "a finite number",
            "int": "an integer",
            "bool": "true or false",
            "str": "a string",
            "enum": "one of " + ", ".join(spec.choices),
            "duration": "a duration >= 0 (seconds, or with s/ms suffix)",
            "msec": "an integer number of milliseconds >= 0",
        }[kind]
        raise PortError(f"port '{spec.name}' expects {expected}; got {value!r}") from None


@dataclass(frozen=True)
class Literal:
    """A port set to a constant in the XML: the converted ``value`` and the XML ``text``."""

    value: Any
    text: str = ""


@dataclass(frozen=True)
class Ref:
    """A port bound to a blackboard entry: ``{key}`` (this tree's scope) or ``{@key}`` (root)."""

    key: str


Binding = Literal | Ref


def parse_binding(spec: PortSpec, text: str) -> Binding:
    """Turn the XML attribute of a port into a binding.

    ``{key}`` and ``{@key}`` bind to the blackboard, ``{=}`` to the entry named like the port;
    anything else is a literal, converted now (so type errors surface when the tree is built).

    Raises
    ------
    PortError
        Literal of the wrong type, a literal on an output port, or a malformed reference.
    """
    stripped = text.strip()
    if stripped.startswith("{") and stripped.endswith("}"):
        key = stripped[1:-1].strip()
        if key == "=":
            key = spec.name
        Blackboard.check_key(key)
        return Ref(key)
    if "{" in stripped or "}" in stripped:
        raise PortError(f"port '{spec.name}': malformed blackboard reference {text!r} (expected '{{key}}')")
    if spec.direction != "input":
        raise PortError(
            f"port '{spec.name}' is an {spec.direction} port and needs a blackboard entry "
            f"('{{key}}'); got the literal {text!r}")
    return Literal(check_port_value(spec, text), text)


class PortValues:
    """The ports of one node instance: its bindings and the blackboard scope it reads.

    Parameters
    ----------
    specs : dict of str to PortSpec
        The node's declared ports.
    bindings : dict of str to Binding
        Resolved bindings (defaults included) for the ports the node may use.
    blackboard : Blackboard
        The scope of the tree the node belongs to.
    """

    __slots__ = ("_specs", "_bindings", "blackboard")

    def __init__(self, specs: dict[str, PortSpec], bindings: dict[str, Binding], blackboard: Blackboard):
        self._specs = specs
        self._bindings = bindings
        self.blackboard = blackboard

    def has(self, name: str) -> bool:
        """True when the port is bound (set in the XML or has a default)."""
        return name in self._bindings

    def binding(self, name: str) -> Binding:
        """How the port is bound; raises PortError when it is not."""
        binding = self._bindings.get(name)
        if binding is None:
            raise PortError(f"port '{name}' is not set and has no default")
        return binding

    def get(self, name: str) -> Any:
        """Current value of an input port, converted to its type.

        Raises
        ------
        PortError
            The port is unbound, or its blackboard entry is missing or of the wrong type.
        """
        binding = self._bindings.get(name)
        if binding is None:
            raise PortError(f"port '{name}' is not set and has no default")
        if type(binding) is Literal:
            return binding.value
        try:
            value = self.blackboard.get(binding.key)
        except KeyError:
            raise PortError(f"port '{name}': blackboard entry '{binding.key}' has not been written") from None
        return check_port_value(self._specs[name], value)

    def set(self, name: str, value: Any) -> None:
        """Write an output port's blackboard entry (a no-op when the port is left unbound)."""
        binding = self._bindings.get(name)
        if binding is None:
            return
        if type(binding) is not Ref:
            raise PortError(f"port '{name}' is bound to a literal and cannot be written")
        self.blackboard.set(binding.key, value)

    def describe(self) -> dict[str, str]:
        """Bindings as text, for display: ``{'altitude': '1.2', 'out': '{pose}'}``."""
        out = {}
        for name, binding in self._bindings.items():
            if isinstance(binding, Literal):
                out[name] = binding.text or repr(binding.value)
            else:
                out[name] = "{" + binding.key + "}"
        return out
