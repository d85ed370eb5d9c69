"""Typed, bounded tunables served over the MAVLink PARAM protocol and saved with ``--params FILE``.

Every package registers its own parameters (PID gains, thresholds, stand-off distance, inspection
time...) before the bridge starts; then the store is frozen, because the PARAM protocol indexes
parameters by position and ground stations cache the list: the set must not change in a session.

Values are kept as the ground station will see them: REAL32 parameters are rounded to float32 on
the way in, INT32 parameters must be whole numbers. Integers travel as the float value of the
integer ("C cast", MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, the pymavlink/MAVProxy/ArduPilot
convention), which the bridge advertises in AUTOPILOT_VERSION.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

__all__ = ["ParamError", "ParamType", "ParamSpec", "SetResult", "ParameterStore", "specs_from_table"]

_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


class ParamError(ValueError):
    """A parameter definition, value or file is invalid."""


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values used here."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One tunable.

    Attributes
    ----------
    name : str
        MAVLink param_id: 1..16 characters, upper-case letters, digits and ``_``, starting with a
        letter (e.g. ``PID_X_KP``).
    default, minimum, maximum : float
        Default and inclusive bounds, in ``unit``.
    type : ParamType
        REAL32 for gains and distances, INT32 for counts and switches.
    unit : str
        Unit of the value ("m", "s", "1/s", "" for dimensionless).
    description : str
        One line, shown by ``docs/mavlink.md`` and ``ParameterStore.describe``.
    """

    name: str
    default: float
    minimum: float
    maximum: float
    type: ParamType = ParamType.REAL32
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ParamError(
                f"ParamSpec.name: expected 1..16 chars of [A-Z0-9_] starting with a letter; got {self.name!r}"
            )
        for label, v in (("default", self.default), ("minimum", self.minimum), ("maximum", self.maximum)):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParamError(f"ParamSpec {self.name}.{label}: expected a finite number; got {v!r}")
        if not self.minimum <= self.maximum:
            raise ParamError(
                f"ParamSpec {self.name}: expected minimum <= maximum; got [{self.minimum}, {self.maximum}]"
            )
        if self.type is ParamType.INT32:
            for label, v in (("default", self.default), ("minimum", self.minimum), ("maximum", self.maximum)):
                if float(v) != int(v) or abs(v) > 2**24:
                    raise ParamError(
                        f"ParamSpec {self.name}.{label}: INT32 needs a whole number with |v| <= 2^24 "
                        f"(exact as float); got {v!r}"
                    )
        if not self.minimum <= self.default <= self.maximum:
            raise ParamError(
                f"ParamSpec {self.name}: default {self.default:g} outside [{self.minimum:g}, {self.maximum:g}]"
            )


def specs_from_table(
    bounds: Mapping[str, tuple[float, float, str, str]],
    defaults: Mapping[str, float],
    *,
    type: ParamType = ParamType.REAL32,
) -> list[ParamSpec]:
    """ParamSpecs from a package's plain table ``name -> (min, max, unit, description)``.

    Lets a package (e.g. ``autopilot.gains.PARAMETER_TABLE``) describe its tunables without
    importing telemetry; ``defaults`` gives each one's current value. A name in one mapping but not
    the other is an error naming it.
    """
    missing = sorted(set(bounds) ^ set(defaults))
    if missing:
        raise ParamError(f"specs_from_table: bounds and defaults must name the same parameters; unmatched: {missing}")
    return [
        ParamSpec(name, float(defaults[name]), float(lo), float(hi), type, unit, text)
        for name, (lo, hi, unit, text) in bounds.items()
    ]


@dataclass(frozen=True)
class SetResult:
    """Outcome of `ParameterStore.set`: the value now in force (the old one when refused)."""

    name: str
    accepted: bool
    value: float
    reason: str = ""


def _as_stored(spec: ParamSpec, value: float) -> float:
    if spec.type is ParamType.REAL32:
        return float(np.float32(value))
    return float(int(value))


class ParameterStore:
    """The vehicle's parameter table, in registration order (that order is the PARAM index).

    Not thread-safe by design: the bridge handles PARAM messages on the executive's tick thread.
    """

    def __init__(self) -> None:
        self._specs: dict[str, ParamSpec] = {}
        self._values: dict[str, float] = {}
        self._frozen = False
        self._version = 0

    # -- definition -------------------------------------------------------------------------
    def register(self, spec: ParamSpec) -> None:
        """Add a parameter (before `freeze`); its value starts at ``spec.default``."""
        if self._frozen:
            raise ParamError(f"ParameterStore.register({spec.name}): the store is frozen (bridge started)")
        if spec.name in self._specs:
            raise ParamError(f"ParameterStore.register: parameter {spec.name} is already registered")
        self._specs[spec.name] = spec
        self._values[spec.name] = _as_stored(spec, spec.default)

    def register_all(self, specs: list[ParamSpec] | tuple[ParamSpec, ...]) -> None:
        """`register` each spec in order."""
        for spec in specs:
            self.register(spec)

    def freeze(self) -> None:
        """No more registrations: the PARAM index of every parameter is now fixed."""
        self._frozen = True

    @property
    def frozen(self) -> bool:
        return self._frozen

    # -- access -----------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self) -> Iterator[str]:
        return iter(self._specs)

    @property
    def version(self) -> int:
        """Incremented on every accepted change; consumers compare it to re-read their gains."""
        return self._version

    def spec(self, name: str) -> ParamSpec:
        """The definition of ``name``; ``KeyError`` naming the known ones if absent."""
        try:
            return self._specs[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}; known: {sorted(self._specs)}") from None

    def get(self, name: str) -> float:
        """Current value of ``name`` (float; INT32 values are whole)."""
        self.spec(name)
        return self._values[name]

    def index(self, name: str) -> int:
        """PARAM index of ``name``."""
        self.spec(name)
        return list(self._specs).index(name)

    def name_at(self, index: int) -> str | None:
        """Name at a PARAM index, None when out of range."""
        if 0 <= index < len(self._specs):
            return list(self._specs)[index]
        return None

    def values(self) -> dict[str, float]:
        """A copy of every current value."""
        return dict(self._values)

    # -- change -----------------------------------------------------------------------------
    def set(self, name: str, value: float) -> SetResult:
        """Apply ``value`` if it is a finite number within bounds (and whole for INT32).

        Refusals leave the old value and say why; they never raise (the ground asked, the vehicle
        answers with PARAM_VALUE either way).
        """
        if name not in self._specs:
            return SetResult(name, False, math.nan, f"unknown parameter {name!r}")
        spec = self._specs[name]
        old = self._values[name]
        try:
            v = float(value)
        except (TypeError, ValueError):
            return SetResult(name, False, old, f"{name}: expected a number; got {value!r}")
        if not math.isfinite(v):
            return SetResult(name, False, old, f"{name}: expected a finite number; got {v}")
        if spec.type is ParamType.INT32 and v != round(v):
            return SetResult(name, False, old, f"{name}: {v:g} is not a whole number")
        stored = _as_stored(spec, v)
        # float32 rounding may step just outside a bound: compare against float32 bounds too.
        lo, hi = _as_stored(spec, spec.minimum), _as_stored(spec, spec.maximum)
        if not (min(lo, spec.minimum) <= stored <= max(hi, spec.maximum)):
            return SetResult(
                name, False, old, f"{name}: {v:g} outside [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}".rstrip()
            )
        if stored != old:
            self._values[name] = stored
            self._version += 1
        return SetResult(name, True, stored)

    def update(self, values: Mapping[str, float], *, where: str = "parameters") -> None:
        """Set many values; all or nothing: raises `ParamError` naming every bad entry."""
        errors = []
        for name, value in values.items():
            if name not in self._specs:
                errors.append(f"unknown parameter {name!r}")
                continue
            trial = ParameterStore()
            trial.register(self._specs[name])
            result = trial.set(name, value)
            if not result.accepted:
                errors.append(result.reason)
        if errors:
            raise ParamError(f"{where}: " + "; ".join(errors))
        for name, value in values.items():
            self.set(name, value)

    # -- files ------------------------------------------------------------------------------
    def load(self, path: str | Path) -> None:
        """Load values from a JSON object ``{"NAME": value, ...}`` (the `save` format).

        A parameter absent from the file keeps its value; an unknown name, a non-number or an
        out-of-bounds value rejects the whole file with a message naming the file and the entries.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ParamError(f"{path}: cannot read a JSON parameter file ({exc})") from exc
        if not isinstance(data, dict):
            raise ParamError(f"{path}: expected a JSON object of NAME: value; got {type(data).__name__}")
        bad = {k: v for k, v in data.items() if isinstance(v, bool) or not isinstance(v, (int, float))}
        if bad:
            raise ParamError(f"{path}: expected numbers; got {bad}")
        self.update(data, where=str(path))

    def save(self, path: str | Path) -> None:
        """Write every value as a JSON object (INT32 as JSON integers), in PARAM index order."""
        out = {}
        for name, spec in self._specs.items():
            v = self._values[name]
            out[name] = int(v) if spec.type is ParamType.INT32 else v
        Path(path).write_text(json.dumps(out, indent=2) + "\n")

    def describe(self) -> list[str]:
        """One line per parameter: name, type, bounds, unit, default, description (for docs)."""
        lines = []
        for spec in self._specs.values():
            lines.append(
                f"{spec.name} ({spec.type.name}, [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}, "
                f"default {spec.default:g}): {spec.description}"
            )
        return lines
