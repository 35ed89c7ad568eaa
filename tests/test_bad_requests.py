"""Bad requests against a real `biartic server --sim`: every one is answered, nothing changes.

Hypothesis generates batches of malformed params and command queries (binary garbage,
invalid UTF-8, deep nesting, oversized payloads, wrong types and keys, unknown names,
extra fields, NaN and Infinity, empty payloads, changes on a wildcard key, values out of
range), each batch sent at once, and checks that every query gets a reply, not a
timeout, that is an error in the queryable's own shape naming the problem. Afterwards
the parameters and the state are as before, no event was published, and the server's
stderr holds no traceback. The decoders of the recorder and the replay are checked the
same way without a process: whatever the payload, a declared request or RequestError.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from contract.messages import Reply
from contract.requests import (
    MAX_REQUEST_BYTES,
    RequestError,
    decode_command,
    decode_params,
    decode_recorder_request,
    decode_replay_control,
)
from tests.bus_helpers import Collector, ServerClient, running_server

BATCH = 100
BATCHES = 100
"""BATCH x BATCHES requests in all; each batch is sent at once and then awaited."""
REPLY_TIMEOUT_S = 10.0
RIG = "badreq"

COMMANDS = ("start", "stop", "estop", "reset", "marker", "inject")
COMMAND_FIELDS = {"marker": ("text",), "inject": ("fault",)}
PARAMS = ("kappa", "ankle_stiffness_Nm_per_rad_kg", "user_mass_kg", "gait_speed_m_s")
OUT_OF_RANGE = {
    "kappa": (-0.5, 1.0001, 2.0, 1e308),
    "ankle_stiffness_Nm_per_rad_kg": (-1.0, 1000.0),
    "user_mass_kg": (-3.0, 0.0, 1000.0),
    "gait_speed_m_s": (-1.0, 0.0, 100.0),
}
"""Values outside any range the parameter table could give (the server's is narrower)."""
BAD_UTF8 = (b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xf0\x28\x8c\x28", b"\x80")
NOT_FINITE = (b"NaN", b"Infinity", b"-Infinity")

BadRequest = tuple[str, bytes, str | None]
"""(key, payload, a fragment the error must contain, or None for any error)."""

json_leaves = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8)
)
json_values = st.recursive(
    json_leaves,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=6,
)
not_numbers = json_values.filter(lambda v: isinstance(v, bool) or not isinstance(v, int | float))
not_strings = json_values.filter(lambda v: not isinstance(v, str))


def _dumps(value: object) -> bytes:
    return json.dumps(value).encode()  # NaN and Infinity as Python writes them


def _command_like(payload: bytes) -> bool:
    """Whether stdlib JSON reads a command name in it (then it might be a good one)."""
    try:
        value = json.loads(payload)
    except (ValueError, RecursionError):
        return False
    return isinstance(value, dict) and value.get("command") in COMMANDS


def _params_like(payload: bytes) -> bool:
    """Whether it is a get (empty) or might be a good set: known names to numbers."""
    if not payload:
        return True
    try:
        value = json.loads(payload)
    except (ValueError, RecursionError):
        return False
    return (
        isinstance(value, dict)
        and bool(value)
        and all(
            k in PARAMS and isinstance(v, int | float) and not isinstance(v, bool)
            for k, v in value.items()
        )
    )


def _not_finite(command: str, token: bytes) -> bytes:
    """The command's own field set to a word JSON does not have."""
    field = COMMAND_FIELDS[command][0]
    return f'{{"command": "{command}", "{field}": '.encode() + token + b"}"


def _nested(depth: int, inside: bytes = b"") -> bytes:
    return b"[" * depth + inside + b"]" * depth


def _oversized(prefix: bytes) -> st.SearchStrategy[bytes]:
    sizes = st.sampled_from((MAX_REQUEST_BYTES + 1, 100_000, 1_000_000))
    return sizes.map(lambda n: prefix + b" " * n)


def _to(
    key: str, payloads: st.SearchStrategy[bytes], fragment: str | None = None
) -> st.SearchStrategy[BadRequest]:
    return payloads.map(lambda payload: (key, payload, fragment))


def command_requests(key: str, wildcard: str) -> st.SearchStrategy[BadRequest]:
    def one(
        payloads: st.SearchStrategy[bytes], fragment: str | None = None
    ) -> st.SearchStrategy[BadRequest]:
        return _to(key, payloads, fragment)

    known = st.sampled_from(COMMANDS)
    extra_field = st.tuples(known, st.text(min_size=1, max_size=8), json_values).filter(
        lambda t: t[1] != "command" and t[1] not in COMMAND_FIELDS.get(t[0], ())
    )
    return st.one_of(
        one(st.binary(max_size=40).filter(lambda p: not _command_like(p))),
        one(st.just(b""), "is empty"),
        one(
            st.sampled_from(BAD_UTF8).map(lambda b: b'{"command": "marker", "text": "' + b + b'"}')
        ),
        one(st.integers(1, 100_000).map(_nested), "payload"),
        one(
            st.integers(1000, 20_000).map(
                lambda n: b'{"command": "start", "x": ' + _nested(n) + b"}"
            ),
            "x",
        ),
        one(_oversized(b'{"command": "marker", "text": ""}'), "at most"),
        one(not_strings.map(lambda v: _dumps({"command": v})), "command"),
        one(not_strings.map(lambda v: _dumps({"command": "marker", "text": v})), "text"),
        one(not_strings.map(lambda v: _dumps({"command": "inject", "fault": v})), "fault"),
        one(
            st.dictionaries(st.text(max_size=6).filter(lambda k: k != "command"), json_values).map(
                _dumps
            ),
            "payload",
        ),
        one(
            st.text(max_size=12)
            .filter(lambda n: n not in COMMANDS)
            .map(lambda n: _dumps({"command": n})),
            "unknown command",
        ),
        extra_field.map(lambda t: (key, _dumps({"command": t[0], t[1]: t[2]}), "is not a field")),
        st.tuples(st.sampled_from(("marker", "inject")), st.sampled_from(NOT_FINITE)).map(
            lambda t: (key, _not_finite(*t), "must be finite")
        ),
        one(
            st.text(max_size=12).map(
                lambda f: _dumps({"command": "inject", "fault": "meteor_" + f})
            ),
            "fault must be one of",
        ),
        st.sampled_from(("start", "stop", "reset", "marker")).map(
            lambda n: (wildcard, _dumps({"command": n}), "must name one rig")
        ),
    )


def params_requests(key: str, wildcard: str) -> st.SearchStrategy[BadRequest]:
    def one(
        payloads: st.SearchStrategy[bytes], fragment: str | None = None
    ) -> st.SearchStrategy[BadRequest]:
        return _to(key, payloads, fragment)

    names = st.sampled_from(PARAMS)
    out_of_range = names.flatmap(lambda n: st.sampled_from(OUT_OF_RANGE[n]).map(lambda v: (n, v)))
    return st.one_of(
        one(st.binary(max_size=40).filter(lambda p: not _params_like(p))),
        one(st.sampled_from(BAD_UTF8).map(lambda b: b'{"kap' + b + b'pa": 0.5}'), "UTF-8"),
        one(st.integers(1, 100_000).map(_nested), "payload"),
        one(st.integers(1000, 20_000).map(lambda n: b'{"kappa": ' + _nested(n) + b"}")),
        one(_oversized(b'{"kappa": 0.5}'), "at most"),
        st.tuples(names, not_numbers).map(lambda t: (key, _dumps({t[0]: t[1]}), t[0])),
        st.text(max_size=12)
        .filter(lambda n: n not in PARAMS)
        .map(lambda n: (key, _dumps({n: 0.5}), "is not a parameter")),
        out_of_range.map(lambda t: (key, _dumps({t[0]: t[1]}), f"{t[0]}: ")),
        st.tuples(names, st.sampled_from((math.nan, math.inf, -math.inf))).map(
            lambda t: (key, _dumps({t[0]: t[1]}), f"{t[0]}: must be finite")
        ),
        one(st.just(b"{}"), "empty object"),
        out_of_range.map(
            lambda t: (key, _dumps({"kappa": 0.5, "gait_speed_m_s": 1.2} | {t[0]: t[1]}), t[0])
        ),
        one(json_values.filter(lambda v: not isinstance(v, dict)).map(_dumps), "payload"),
        one(st.sampled_from((b" ", b"\n", b"\x00")), "payload"),
        names.map(lambda n: (wildcard, _dumps({n: 0.5}), "one rig")),
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ServerClient, Path]]:
    log = tmp_path_factory.mktemp("bad_requests") / "server.stderr"
    with log.open("wb") as stderr, running_server(RIG, stderr=stderr) as client:
        yield client, log


def _replies(handler: zenoh.handlers.Handler[zenoh.Reply]) -> list[tuple[bool, bytes]]:
    out = []
    for reply in handler:
        if reply.ok is not None:
            out.append((True, reply.ok.payload.to_bytes()))
        elif reply.err is not None:
            out.append((False, reply.err.payload.to_bytes()))
    return out


def _problem(kind: str, replies: list[tuple[bool, bytes]], fragment: str | None) -> str:
    """What is wrong with the replies to one bad request; empty if they are right."""
    if not replies:
        return "no reply"
    for ok, body in replies:
        error, wrong = _error_of(kind, ok, body)
        if wrong:
            return wrong
        if not error or "internal error" in error:
            return f"error {error!r}"
        if fragment is not None and fragment not in error:
            return f"error {error!r} does not name {fragment!r}"
    return ""


def _error_of(kind: str, ok: bool, body: bytes) -> tuple[str, str]:
    """(the error of a refusal, what is wrong with the reply's shape)."""
    if kind == "params":  # an error reply {error, fields}
        refusal = json.loads(body)
        if ok or not isinstance(refusal, dict) or not isinstance(refusal.get("fields"), dict):
            return "", f"not an error reply of {{error, fields}}: {body[:80]!r}"
        return str(refusal.get("error", "")), ""
    reply = msgspec.json.decode(body, type=Reply)  # an ordinary reply, not ok
    if not ok or reply.ok:
        return "", f"not a refusal in a Reply: {body[:80]!r}"
    return reply.error, ""


def test_every_bad_request_is_answered_with_an_error_and_changes_nothing(
    server: tuple[ServerClient, Path],
) -> None:
    client, log = server
    keys = client.keys
    session = client.session
    _, params_before = client.get(keys.params)
    events, statuses = Collector(), Collector()
    watchers = [
        session.declare_subscriber(keys.events, events.add_json),
        session.declare_subscriber(keys.status, statuses.add_json),
    ]
    kinds = {"biartic/*/params": "params", "biartic/*/command": "command"}
    kinds |= {keys.params: "params", keys.command: "command"}
    sent = 0

    @settings(
        max_examples=BATCHES,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(
        st.lists(
            command_requests(keys.command, "biartic/*/command")
            | params_requests(keys.params, "biartic/*/params"),
            min_size=BATCH,
            max_size=BATCH,
        )
    )
    def batch(requests: list[BadRequest]) -> None:
        nonlocal sent
        handlers = [
            session.get(key, payload=payload, attachment=b"fuzz", timeout=REPLY_TIMEOUT_S)
            for key, payload, _ in requests
        ]
        sent += len(handlers)
        problems = [
            f"{key} {payload[:60]!r}: {problem}"
            for (key, payload, fragment), handler in zip(requests, handlers, strict=True)
            if (problem := _problem(kinds[key], _replies(handler), fragment))
        ]
        assert not problems, "\n".join(problems)

    try:
        batch()
        _, params_after = client.get(keys.params)
        assert params_after == params_before
        client.wait_for(lambda: len(statuses.snapshot()) >= 2)
        assert {s["state"] for s in statuses.snapshot()} == {"idle"}
        time.sleep(0.1)  # an event of the last batch would be on its way by now
        assert events.snapshot() == []
    finally:
        for watcher in watchers:
            watcher.undeclare()  # type: ignore[no-untyped-call]
    assert sent >= 10_000
    assert client.process.poll() is None
    assert "Traceback" not in log.read_text(errors="replace")


@settings(max_examples=2000, derandomize=True, database=None, deadline=None)
@given(
    st.one_of(
        st.binary(max_size=64),
        json_values.map(_dumps),
        st.dictionaries(
            st.sampled_from(("command", "on", "text", "speed", "t_s")), json_values
        ).map(_dumps),
        st.sampled_from(("record", "notes", "play", "pause", "speed", "seek", "position")).flatmap(
            lambda c: st.dictionaries(st.text(max_size=6), json_values, max_size=2).map(
                lambda d: _dumps({**d, "command": c})
            )
        ),
    )
)
def test_recorder_and_replay_decoders_answer_anything(payload: bytes) -> None:
    """Whatever arrives, each decoder gives its declared request or RequestError with a
    message that can be sent, never another exception."""
    refusals = []
    for decode in (decode_recorder_request, decode_replay_control, decode_command, decode_params):
        try:
            decode(payload)
        except RequestError as error:
            refusals.append(error)
    for refusal in refusals:
        assert str(refusal)
        assert refusal.problems
        msgspec.json.encode({"error": str(refusal), "fields": refusal.problems})
