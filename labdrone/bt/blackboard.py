"""A BehaviorTree.CPP-style blackboard: one scope per tree instance, remapped into its parent.

Why not ``py_trees.blackboard``: its storage is a class attribute shared by the whole process
(two trees in one test see each other's keys) and its scoping is by namespace strings with
per-client access declarations. BT.CPP gives every SubTree an isolated scope whose ports are
remapped to entries of the parent (``port="{parent_key}"``), or all at once with
``_autoremap="true"``, and reaches the root scope with ``@key``. This class is that model, small
and explicit; an instance is created per tree instance by the executive.
"""

from __future__ import annotations

import re
from typing import Any, Iterator

__all__ = ["Blackboard"]

_KEY = re.compile(r"@?[A-Za-z_][A-Za-z0-9_]*\Z")


class Blackboard:
    """One scope of entries.

    Parameters
    ----------
    parent : Blackboard or None
        The scope of the tree that contains this one (None for the root scope).
    remap : dict of str to str
        Local key -> key in ``parent`` (may itself be ``@key``): reads and writes of the local key go
        to the parent's entry.
    autoremap : bool
        Every key not starting with ``_`` and not set locally by a literal lives in the parent
        (BT.CPP ``_autoremap="true"``).
    """

    __slots__ = ("_entries", "_remap", "_parent", "_root", "_autoremap")

    def __init__(self, *, parent: "Blackboard | None" = None, remap: dict[str, str] | None = None,
                 autoremap: bool = False):
        if (remap or autoremap) and parent is None:
            raise ValueError("Blackboard: remapping needs a parent scope")
        self._entries: dict[str, Any] = {}
        self._remap: dict[str, str] = dict(remap or {})
        for local, target in self._remap.items():
            self.check_key(local)
            self.check_key(target)
        self._parent = parent
        self._root: Blackboard = parent._root if parent is not None else self
        self._autoremap = autoremap

    @staticmethod
    def check_key(key: str) -> str:
        """Validate an entry name (identifier, optionally prefixed by ``@`` for the root scope).

        Raises
        ------
        ValueError
            Naming the key that came.
        """
        if not isinstance(key, str) or not _KEY.match(key):
            raise ValueError(f"blackboard key must be an identifier (optionally '@name'); got {key!r}")
        return key

    @property
    def root(self) -> "Blackboard":
        return self._root

    def _resolve(self, key: str) -> tuple["Blackboard", str]:
        bb = self
        while True:
            if not key:
                raise KeyError(key)
            if key[0] == "@":
                bb, key = bb._root, key[1:]
                continue
            target = bb._remap.get(key)
            if target is not None:
                bb, key = bb._parent, target  # type: ignore[assignment]
                continue
            if bb._autoremap and key[0] != "_" and key not in bb._entries:
                bb = bb._parent  # type: ignore[assignment]
                continue
            return bb, key

    def get(self, key: str) -> Any:
        """Value of ``key``; raises KeyError when it has not been written."""
        bb, local = self._resolve(key)
        return bb._entries[local]

    def contains(self, key: str) -> bool:
        bb, local = self._resolve(key)
        return local in bb._entries

    def set(self, key: str, value: Any) -> None:
        """Write ``key`` (to the parent's entry when remapped); raises ValueError for a bad key."""
        self.check_key(key)
        bb, local = self._resolve(key)
        bb._entries[local] = value

    def unset(self, key: str) -> None:
        """Remove ``key`` (from the parent's scope when remapped); no error if absent."""
        bb, local = self._resolve(key)
        bb._entries.pop(local, None)

    def set_local(self, key: str, value: Any) -> None:
        """Write an entry of this very scope, bypassing remapping (SubTree literal ports)."""
        self.check_key(key)
        self._entries[key] = value

    def keys(self) -> Iterator[str]:
        """Keys stored in this scope (not those it remaps)."""
        return iter(tuple(self._entries))

    def snapshot(self) -> dict[str, Any]:
        """Copy of this scope's own entries."""
        return dict(self._entries)
