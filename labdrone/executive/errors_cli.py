"""Printing tree errors for the CLI: every ``file:line: message`` on stderr, never a traceback."""

from __future__ import annotations

import sys

from labdrone.bt.errors import TreeError

__all__ = ["report_tree_error"]


def report_tree_error(exc: TreeError, *, prog: str) -> int:
    """Print every problem ``exc`` carries; returns the exit status 2."""
    for err in exc.errors:
        print(str(err), file=sys.stderr)
    if len(exc.errors) > 1:
        print(f"labdrone {prog}: {len(exc.errors)} problems", file=sys.stderr)
    return 2
