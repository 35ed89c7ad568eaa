"""Answering a query: every one gets a reply, even when its handler has a bug.

An exception in a queryable's callback is only logged by Zenoh, and the client waits for
its timeout. Each queryable of biartic (the server's, the recorder's, a replay's) runs
its handler through `answer`: a request that is not one is the handler's to refuse (the
decoders of contract/requests.py name the problem), and anything the handler did not
expect is logged here with its traceback and still answered, in the queryable's own error
shape, naming the error. Dataflow position: between Zenoh and each queryable's handler.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable

import zenoh


def answer(
    query: zenoh.Query,
    handle: Callable[[zenoh.Query], None],
    fail: Callable[[zenoh.Query, str], None],
    who: str,
) -> None:
    """Run `handle(query)`; if it raises, log it and `fail(query, why)` instead."""
    try:
        handle(query)
    except Exception as error:  # a bug: it is logged, and the client still hears of it
        why = f"internal error answering {query.key_expr}: {type(error).__name__}: {error}"
        print(f"{who}: {why}", file=sys.stderr)
        traceback.print_exc(file=sys.stderr)
        try:
            fail(query, why)
        except Exception as again:  # the reply itself failed: nothing more can be sent
            print(f"{who}: could not answer {query.key_expr}: {again!r}", file=sys.stderr)
