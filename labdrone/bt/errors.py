"""Errors of tree files: every message reads ``file:line: what is wrong``."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["TreeError", "closest_names"]


class TreeError(ValueError):
    """A tree file that cannot be loaded, validated or built.

    Parameters
    ----------
    message : str
        What is wrong, what was expected and what came (no location prefix).
    file : str
        The tree file (as given, or resolved from an include).
    line : int
        1-based line of the offending element; 0 when the whole file is concerned.
    """

    def __init__(self, message: str, *, file: str, line: int = 0):
        self.message = message
        self.file = str(file)
        self.line = int(line)
        super().__init__(f"{self.file}:{self.line}: {message}")
        #: every problem found in the same pass, this one first (the builder reports them all)
        self.errors: tuple[TreeError, ...] = (self,)


def closest_names(name: str, known: Iterable[str], *, n: int = 3) -> str:
    """A "; closest known: A, B" suffix for error messages (empty when nothing is close)."""
    matches = difflib.get_close_matches(name, list(known), n=n, cutoff=0.6)
    return f"; closest known: {', '.join(matches)}" if matches else ""
