"""Handing data from the tick thread to the web server's event loop without ever waiting.

`Mailbox.put` (tick thread) appends to a bounded deque -- when it is full the oldest item is
dropped and counted, so a slow or stalled server costs the tick nothing but the append -- and
asks the loop, at most once until it has drained the box, to call the box's callback
(``loop.call_soon_threadsafe``: a write to the loop's self-pipe). `Mailbox.take` runs on the
loop. Frames and state snapshots each go through their own box.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

__all__ = ["Mailbox"]

T = TypeVar("T")


class Mailbox(Generic[T]):
    """A drop-oldest hand-over of at most ``size`` items (see the module docstring)."""

    def __init__(self, size: int = 1) -> None:
        if size < 1:
            raise ValueError(f"Mailbox.size: expected >= 1; got {size!r}")
        self._items: deque[T] = deque(maxlen=size)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._callback: Callable[[], None] | None = None
        self._wake_pending = False
        self.put_count = 0
        self.dropped = 0

    def attach(self, loop: asyncio.AbstractEventLoop, callback: Callable[[], None]) -> None:
        """Call ``callback()`` on ``loop`` when items arrive (once per batch)."""
        self._loop, self._callback = loop, callback

    def detach(self) -> None:
        self._loop = self._callback = None

    def put(self, item: T) -> None:
        """Append ``item`` (any thread); never blocks."""
        items = self._items
        if len(items) == items.maxlen:
            self.dropped += 1
        items.append(item)
        self.put_count += 1
        loop = self._loop
        if loop is not None and not self._wake_pending:
            self._wake_pending = True
            try:
                loop.call_soon_threadsafe(self._wake)
            except RuntimeError:  # the loop closed: nobody is listening any more
                self._wake_pending = False

    def _wake(self) -> None:
        self._wake_pending = False
        callback = self._callback
        if callback is not None:
            callback()

    def take(self) -> list[T]:
        """Every item waiting, oldest first."""
        out = []
        items = self._items
        while items:
            out.append(items.popleft())
        return out
