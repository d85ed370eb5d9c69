"""A lab description with some keys overridden (``labdrone campaign --set mission.inspect_s=30``).

`parse_override` reads one ``KEY=VALUE``: the key is a dotted path into the lab's TOML, the form
its error messages use (``mission.inspect_s``, ``sim.video.delay_s``, ``instruments[1].width_m``),
the value a TOML value (``30``, ``0.12``, ``true``, ``[1.0, 2.0]``, ``"text"``) or else a bare
string. `lab_with_overrides` applies them to a lab file and validates the result with the lab's
own reader (`labdrone.lab.parse_lab`): an unknown key or a bad value raises the same
`LabConfigError` a bad file does, naming the key. It then writes the variant as a TOML file, for
everything that takes a lab path (`labdrone.executive.session.open_session`).

The variant lives in another directory than its source, so the source's relative file paths
(textures, templates, scripts) are made absolute in it: every string value that names an existing
file or directory relative to the source's directory and looks like a path (has a ``/`` or a
``.``) is replaced by the absolute path. The written file is read back with `load_lab` before it
is handed out.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from labdrone.config_reader import LabConfigError

__all__ = ["absolute_paths", "apply_overrides", "dump_toml", "lab_with_overrides", "parse_override"]

_SEGMENT = re.compile(r"^([A-Za-z0-9_-]+)(?:\[(\d+)\])?$")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def parse_override(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> (key, value): VALUE read as a TOML value, else kept as a string."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise LabConfigError(f"override {text!r}: expected KEY=VALUE (e.g. mission.inspect_s=30)")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the parsed TOML ``data`` with every ``key -> value`` set (see the module
    docstring). A path through something that is not a table, or an index past an array's end,
    raises `LabConfigError`; a new key is added (the lab reader then refuses it as unknown)."""
    out = _copy(data)
    for key, value in overrides.items():
        node: Any = out
        segments = key.split(".")
        for depth, segment in enumerate(segments):
            m = _SEGMENT.match(segment)
            if m is None:
                raise LabConfigError(f"override {key}: {segment!r} is not a key or key[index]")
            name, index = m.group(1), m.group(2)
            where = ".".join(segments[:depth + 1])
            last = depth == len(segments) - 1
            if not isinstance(node, dict):
                raise LabConfigError(f"override {key}: {'.'.join(segments[:depth])} is not a table")
            if index is None:
                if last:
                    node[name] = value
                else:
                    node = node.setdefault(name, {})
                continue
            items = node.get(name)
            if not isinstance(items, list) or int(index) >= len(items):
                size = len(items) if isinstance(items, list) else 0
                raise LabConfigError(f"override {key}: {where}: no such item (the lab has {size})")
            if last:
                items[int(index)] = value
            else:
                node = items[int(index)]
    return out


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def absolute_paths(v: Any, base: Path) -> Any:
    """``v`` (parsed TOML) with every string that names an existing file or directory relative to
    ``base`` and looks like a path (has a ``/`` or a ``.``) replaced by its absolute path."""
    if isinstance(v, dict):
        return {k: absolute_paths(x, base) for k, x in v.items()}
    if isinstance(v, list):
        return [absolute_paths(x, base) for x in v]
    if isinstance(v, str) and ("/" in v or "." in v) and not Path(v).is_absolute() and (base / v).exists():
        return str((base / v).resolve())
    return v


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x, where)}" for k, x in v.items()) + "}"
    raise LabConfigError(f"{where}: cannot write a {type(v).__name__} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dump_toml(data: Mapping[str, Any]) -> str:
    """``data`` (what `tomllib` reads: tables, arrays of tables, strings, numbers, booleans,
    arrays) as TOML text that reads back equal."""
    lines: list[str] = []

    def table(d: Mapping[str, Any], prefix: str) -> None:
        for k, v in d.items():
            if not isinstance(v, dict) and not _is_table_array(v):
                lines.append(f"{_key(k)} = {_value(v, prefix + k)}")
        for k, v in d.items():
            path = f"{prefix}{_key(k)}"
            if isinstance(v, dict):
                lines.extend(["", f"[{path}]"])
                table(v, path + ".")
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{path}]]"])
                    table(item, path + ".")

    table(data, "")
    text = "\n".join(lines).lstrip("\n") + "\n"
    if tomllib.loads(text) != data:  # a key order or type the writer does not keep: say so, never write it wrong
        raise LabConfigError("dump_toml: the written text does not read back as the document")
    return text


def lab_with_overrides(source: str | Path, overrides: Mapping[str, Any], directory: str | Path) -> Path:
    """The lab ``source`` with ``overrides`` applied, validated and written as
    ``directory/lab.toml`` (see the module docstring); ``source`` itself when there are none.

    Raises `LabConfigError` naming the key for a bad override (unknown key, bad value).
    """
    from labdrone.lab import (  # this module is imported by none of labdrone.lab's
        load_lab,
        parse_lab,
    )

    src = Path(source).resolve()
    if not overrides:
        return src
    try:
        data = tomllib.loads(src.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LabConfigError(f"{src}: lab description not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise LabConfigError(f"{src}: not valid TOML: {exc}") from None
    changed = apply_overrides(absolute_paths(data, src.parent), overrides)
    parse_lab(_copy(changed), file=src)  # the lab's own checks, messages naming the key
    out = Path(directory) / "lab.toml"
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"# {src} with overrides {json.dumps(dict(overrides), default=str)}\n"
    out.write_text(header + dump_toml(changed), encoding="utf-8")
    load_lab(out)
    return out
