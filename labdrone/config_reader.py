"""`TableReader`: typed, validated access to one TOML table that knows its dotted path.

The lab description (`labdrone.lab`) and the simulator's ``[sim]`` section
(`labdrone.drone.sim.config`) are read through it, so every bad value is refused the same way: a
`LabConfigError` naming the file, the key as a dotted path (``instruments[1].width_m``), what was
expected and what came. Unknown keys are refused by `TableReader.finish` (a typo must not silently
fall back to a default).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

__all__ = ["LabConfigError", "TableReader"]


class LabConfigError(ValueError):
    """A lab description that cannot be used; the message names file, key, expected and got."""




class TableReader:
    """Typed, validated access to one TOML table; every error names file, key, expected, got.

    Used by `parse_lab` and by the simulator's `[sim]` parser. Call `finish` once all keys have
    been read: any key left over is refused as unknown.
    """

    def __init__(self, table: dict[str, Any], *, file: Path, path: str = "") -> None:
        self._table = table
        self._file = file
        self._path = path
        self._used: set[str] = set()

    @property
    def file(self) -> Path:
        return self._file

    def key(self, name: str) -> str:
        return f"{self._path}.{name}" if self._path else name

    def error(self, name: str, expected: str, got: Any) -> LabConfigError:
        return LabConfigError(f"{self._file}: {self.key(name)}: expected {expected}; got {got!r}")

    def has(self, name: str) -> bool:
        """Whether the optional key ``name`` is present (it counts as known either way)."""
        self._used.add(name)
        return name in self._table

    def _get(self, name: str, default: Any, expected: str) -> Any:
        self._used.add(name)
        if name in self._table:
            return self._table[name]
        if default is _REQUIRED:
            raise LabConfigError(f"{self._file}: {self.key(name)}: missing; expected {expected}")
        return default

    def float(self, name: str, default: Any = None, *, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False) -> float:
        """A finite number within [lo, hi] (or (lo, hi] with ``lo_open``); ints accepted."""
        bounds = _bounds_text(lo, hi, lo_open)
        default = _REQUIRED if default is None else default
        v = self._get(name, default, f"a number{bounds}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.error(name, f"a number{bounds}", v)
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            raise self.error(name, f"a number{bounds}", v)
        return float(v)

    def int(self, name: str, default: Any = None, *, lo: int | None = None, hi: int | None = None) -> int:
        """An integer within [lo, hi]."""
        bounds = _bounds_text(lo, hi, False)
        default = _REQUIRED if default is None else default
        v = self._get(name, default, f"an integer{bounds}")
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(name, f"an integer{bounds}", v)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(name, f"an integer{bounds}", v)
        return int(v)

    def bool(self, name: str, default: Any = None) -> bool:
        v = self._get(name, _REQUIRED if default is None else default, "true or false")
        if not isinstance(v, bool):
            raise self.error(name, "true or false", v)
        return v

    def str(self, name: str, default: Any = None, *, choices: tuple[str, ...] | None = None) -> str:
        expected = f"one of {', '.join(repr(c) for c in choices)}" if choices else "a non-empty string"
        v = self._get(name, _REQUIRED if default is None else default, expected)
        if not isinstance(v, str) or not v or (choices is not None and v not in choices):
            raise self.error(name, expected, v)
        return v

    def vec(self, name: str, n: int, default: Any = None, *, lo: float | None = None,
            hi: float | None = None) -> tuple[float, ...]:
        """An array of ``n`` finite numbers, each within [lo, hi]."""
        bounds = _bounds_text(lo, hi, False)
        expected = f"an array of {n} numbers{bounds}"
        v = self._get(name, _REQUIRED if default is None else default, expected)
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.error(name, expected, v)
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.error(name, expected, v)
            if (lo is not None and x < lo) or (hi is not None and x > hi):
                raise self.error(name, expected, v)
        return tuple(float(x) for x in v)

    def path(self, name: str, default: Any = None) -> Path:
        """A file path relative to the TOML file; the file must exist."""
        rel = self.str(name, default)
        p = (self._file.parent / rel).resolve()
        if not p.is_file():
            raise self.error(name, f"an existing file (relative to {self._file.parent})", rel)
        return p

    def table(self, name: str, *, required: bool = True) -> "TableReader":
        """The sub-table ``name`` (an empty one if absent and not required)."""
        v = self._get(name, _REQUIRED if required else {}, "a table")
        if not isinstance(v, dict):
            raise self.error(name, "a table", v)
        return TableReader(v, file=self._file, path=self.key(name))

    def tables(self, name: str, *, min_count: int = 0) -> list["TableReader"]:
        """The array of tables ``name`` (``[[name]]``), each with its indexed path."""
        expected = f"an array of at least {min_count} tables" if min_count else "an array of tables"
        v = self._get(name, _REQUIRED if min_count else [], expected)
        if not isinstance(v, list) or len(v) < min_count or not all(isinstance(t, dict) for t in v):
            raise self.error(name, expected, v)
        return [TableReader(t, file=self._file, path=f"{self.key(name)}[{i}]") for i, t in enumerate(v)]

    def finish(self) -> None:
        """Refuse keys that were never read (typos, misplaced settings)."""
        unknown = sorted(set(self._table) - self._used)
        if unknown:
            raise LabConfigError(
                f"{self._file}: {self.key(unknown[0])}: unknown key; expected one of "
                f"{', '.join(sorted(self._used)) or '(none)'}; got {unknown[0]!r}"
            )


_REQUIRED = object()


def _bounds_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f" <= {hi}"
    return ""
