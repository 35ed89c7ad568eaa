"""viser's message buffer, made safe to feed from the console's own threads.

The console changes the scene and the page from its threads (the refresh loop, Zenoh's
callbacks), as viser allows. viser's `AsyncMessageBuffer.push` then calls
`asyncio.Event.set()` on the buffer's event from that thread, to be readable at once,
and again through `call_soon_threadsafe` to wake the waiting senders. The first call
walks the event's waiters while the event loop's thread adds and removes them (one per
browser), so with many browsers it fails now and then with "deque mutated during
iteration" and the console's refresh loop dies. `install()` gives every buffer an event
whose `set()` from another thread only marks it set, and whose `set()` on the loop's own
thread wakes the waiters: what asyncio's does, on one thread.
Dataflow position: installed once when console/app.py is imported.
"""

from __future__ import annotations

import asyncio
from typing import Any

from viser.infra._async_message_buffer import AsyncMessageBuffer


class LoopSafeEvent(asyncio.Event):
    """An asyncio.Event whose set() may be called from any thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._owner_loop = loop

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        self._value = True  # readable at once, from any thread
        if running is not self._owner_loop:
            return  # the loop's own set(), queued by viser beside this call, wakes them
        waiters: Any = self._waiters
        for waiter in waiters:
            if not waiter.done():
                waiter.set_result(True)


_viser_init = AsyncMessageBuffer.__init__


def _init_with_loop_safe_event(self: AsyncMessageBuffer, *args: Any, **kwargs: Any) -> None:
    _viser_init(self, *args, **kwargs)
    self.message_event = LoopSafeEvent(self.event_loop)


def install() -> None:
    """Every AsyncMessageBuffer made from now on gets a LoopSafeEvent; idempotent."""
    AsyncMessageBuffer.__init__ = _init_with_loop_safe_event  # type: ignore[method-assign]
