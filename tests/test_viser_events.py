"""viser's message buffer fed from another thread (console/viser_events.py)."""

from __future__ import annotations

import asyncio
import threading

from viser.infra._async_message_buffer import AsyncMessageBuffer

from console.viser_events import LoopSafeEvent, install


def test_a_set_from_another_thread_marks_the_event_and_the_loops_own_set_wakes() -> None:
    loop = asyncio.new_event_loop()
    try:
        event = LoopSafeEvent(loop)
        woken: list[bool] = []

        async def wait() -> None:
            waiter = loop.create_task(event.wait())
            await asyncio.sleep(0)  # the waiter is queued on the event
            other = threading.Thread(target=event.set)  # what viser's push does first
            other.start()
            other.join()
            assert event.is_set()  # readable at once ...
            assert not waiter.done()  # ... without touching the loop's waiters
            loop.call_soon_threadsafe(event.set)  # what viser's push does next
            await asyncio.wait_for(waiter, 5.0)
            woken.append(True)

        loop.run_until_complete(wait())
        assert woken == [True]
    finally:
        loop.close()


def test_every_new_message_buffer_gets_the_event() -> None:
    install()
    loop = asyncio.new_event_loop()
    try:
        buffer = AsyncMessageBuffer(loop, persistent_messages=False)
        assert isinstance(buffer.message_event, LoopSafeEvent)
    finally:
        loop.close()
