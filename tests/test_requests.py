"""The request decoders of contract/requests.py: good requests decode into their
declarations, and each kind of bad one is refused with a message naming the field.

Also the one schema implementation (`biartic schema` and the session files') and the
design's declaration, whose JSON must stay the one recordings already hold.
"""

from __future__ import annotations

import json
import math

import msgspec
import pytest

from contract.design import ControllerDesign, SeaControllerDesign
from contract.requests import (
    MAX_REQUEST_BYTES,
    NOTES_MAX_CHARS,
    EstopCommand,
    InjectCommand,
    MarkerCommand,
    NotesRequest,
    RecordRequest,
    RequestError,
    StartCommand,
    command_name,
    decode_command,
    decode_params,
    decode_recorder_request,
)
from contract.schemas import named_schema, schema_document, schema_names
from recordings.format import json_schema


def _json(value: object) -> bytes:
    return json.dumps(value).encode()  # NaN and Infinity as Python writes them


@pytest.mark.parametrize(
    ("payload", "request_"),
    [
        (b'{"command": "start"}', StartCommand()),
        (b' {"command":"estop"}\n', EstopCommand()),
        (b'{"command": "marker"}', MarkerCommand(text="")),
        (b'{"command": "marker", "text": "trial 3"}', MarkerCommand(text="trial 3")),
        (b'{"command": "inject", "fault": "stall"}', InjectCommand(fault="stall")),
    ],
)
def test_good_commands_decode(payload: bytes, request_: object) -> None:
    assert decode_command(payload) == request_


def test_a_command_encodes_as_docs_bus_md_spells_it() -> None:
    assert msgspec.json.encode(MarkerCommand(text="x")) == b'{"command":"marker","text":"x"}'
    assert msgspec.json.encode(StartCommand()) == b'{"command":"start"}'
    assert command_name(InjectCommand(fault="stall")) == "inject"


@pytest.mark.parametrize(
    ("payload", "field", "why"),
    [
        (None, "payload", "is empty"),
        (b"", "payload", "is empty"),
        (b"not json", "payload", "is not valid JSON"),
        (b"\xff\xfe\x00", "payload", "is not valid JSON"),
        (b'{"command": "marker", "text": "\xed\xa0\x80"}', "payload", "is not valid UTF-8"),
        (b'"start"', "payload", 'must be {"command": "<name>", ...}'),
        (b'{"text": "x"}', "payload", 'must be {"command": "<name>", ...}'),
        (b"[" * 100_000, "payload", f"a request has at most {MAX_REQUEST_BYTES}"),
        (b"[" * 50_000 + b"]" * 10_000, "payload", 'must be {"command": "<name>", ...}'),
        (b'{"command": "start", "x": ' + b"[" * 20_000 + b"]" * 20_000 + b"}", "x", "not a"),
        (b'{"command": "launch"}', "command", "unknown command 'launch' (start, stop"),
        (b'{"command": 5}', "command", "must be a string"),
        (b'{"command": "start", "text": "x"}', "text", "is not a field of start"),
        (b'{"command": "start", "a\\nb`": 1}', "a\nb`", "is not a field of start"),
        (b'{"command": "marker", "text": 5}', "text", "must be a string, got int"),
        (b'{"command": "inject"}', "fault", "missing"),
        (b'{"command": "inject", "fault": NaN}', "fault", "must be finite, got nan"),
        (b'{"command": "inject", "fault": null}', "fault", "must be a string, got null"),
    ],
)
def test_bad_commands_name_the_problem(payload: bytes | None, field: str, why: str) -> None:
    with pytest.raises(RequestError) as caught:
        decode_command(payload)
    assert why in caught.value.problems[field]
    assert why in str(caught.value)
    msgspec.json.encode(caught.value.problems)  # always sendable


def test_a_long_name_is_quoted_short() -> None:
    with pytest.raises(RequestError) as caught:
        decode_command(_json({"command": "x" * 10_000}))
    assert len(str(caught.value)) < 200


def test_good_params_decode() -> None:
    assert decode_params(b'{"kappa": 0.4, "user_mass_kg": 70}') == {
        "kappa": 0.4,
        "user_mass_kg": 70.0,
    }
    assert decode_params(b"{}") == {}  # empty is the server's to refuse (apply_update)


def test_bad_params_name_every_field() -> None:
    payload = b'{"a": "0.5", "b": true, "c": null, "d": [1], "e": {"f": 1}, "g": 1e999, "h": 1}'
    with pytest.raises(RequestError) as caught:
        decode_params(payload)
    assert caught.value.problems == {
        "a": "must be a number, got str",
        "b": "must be a number, got bool",
        "c": "must be a number, got null",
        "d": "must be a number, got array",
        "e": "must be a number, got object",
        "g": "must be finite, got 1e999",
    }


@pytest.mark.parametrize(
    ("payload", "field", "why"),
    [
        (_json({"kappa": math.nan}), "kappa", "must be finite, got nan"),
        (_json({"kappa": math.inf}), "kappa", "must be finite, got inf"),
        (_json({"kappa": 0.1, "gait_speed_m_s": -math.inf}), "gait_speed_m_s", "got -inf"),
        (_json({'k"\\': math.nan}), 'k"\\', "must be finite, got nan"),
        (b'{"kappa": [NaN]}', "payload", "NaN at byte 11"),
        (b"[0.5]", "payload", "must be a JSON object of parameter names to numbers"),
        (b"{kappa: 0.5", "payload", "is not valid JSON"),
        (b'{"kappa": ' + b"[" * 5000 + b"]" * 5000 + b"}", "payload", "nested too deeply"),
        (b" " * (MAX_REQUEST_BYTES + 1), "payload", "a request has at most"),
    ],
)
def test_bad_params_name_the_problem(payload: bytes, field: str, why: str) -> None:
    with pytest.raises(RequestError) as caught:
        decode_params(payload)
    assert why in caught.value.problems[field]


def test_recorder_requests_decode_and_refuse_by_field() -> None:
    assert decode_recorder_request(b'{"command": "record", "on": true}') == RecordRequest(on=True)
    assert decode_recorder_request(_json({"command": "notes", "text": "ok"})) == NotesRequest(
        text="ok"
    )
    bad = {
        b'{"command": "record", "on": 1}': ("on", "must be true or false, got int"),
        b'{"command": "record"}': ("on", "missing"),
        b'{"command": "erase"}': ("command", "unknown command 'erase' (record, notes)"),
        _json({"command": "notes", "text": "x" * (NOTES_MAX_CHARS + 1)}): (
            "text",
            f"must be a string of at most {NOTES_MAX_CHARS} characters",
        ),
    }
    for payload, (field, why) in bad.items():
        with pytest.raises(RequestError) as caught:
            decode_recorder_request(payload)
        assert caught.value.problems == {field: why}


def test_the_schema_document_holds_every_message_and_request() -> None:
    document = schema_document()
    assert set(document["messages"]) | set(document["requests"]) == set(schema_names())
    assert document["$defs"]["MarkerCommand"]["properties"]["command"] == {"enum": ["marker"]}
    telemetry = document["$defs"]["TelemetrySample"]["properties"]
    assert telemetry["kappa"]["type"] == ["number", "null"]  # NaN travels as null
    speed = document["$defs"]["SpeedControl"]["properties"]["speed"]
    assert speed["type"] == "number"  # a request's numbers are never null
    for name in schema_names():
        json.dumps(named_schema(name))


def test_session_files_carry_the_same_schemas() -> None:
    schema = json.loads(json_schema("status"))
    assert schema == named_schema("Status")
    assert set(schema["$defs"]["RigState"]["enum"]) == {
        "idle",
        "running",
        "stopping",
        "estop",
        "fault",
        "experiment",
        "homing",
    }


def test_the_design_keeps_its_json() -> None:
    """What recordings hold in controller_design.json decodes, and encodes back the same."""
    ankle = {
        "model": {
            "inertia": 0.5, "damping": 3.0, "current_gain_per_A": 7.0, "stiffness": 400.0,
            "output_unit": "Nm", "current_limit_A": 30.0,
        },
        "period_s": 0.001, "feedforward_gain": [1.0, 2.0], "prefilter": 1.5,
        "feedforward_current_limit_A": 22.5, "feedback_gain": [0.1, 0.2, 0.3],
        "proportional_gain": 0.14, "integral_gain": 0.3, "antiwindup_time_constant_s": 0.01,
        "feedforward_weights": [1.0, 0.5], "feedback_weights": [2.0, 0.0, 200.0],
        "feedforward_bandwidth_Hz": 8.0, "feedback_bandwidth_Hz": 2.5,
        "feedforward_poles_Hz": [[-5.0, 3.0], [-5.0, -3.0]], "feedback_poles_Hz": [[-2.0, 0.0]],
        "feedforward_group_delay_s": 0.02,
    }  # fmt: skip
    recorded = {
        "controller": "ff-pisf",
        "period_s": 0.001,
        "ankle": ankle,
        "bowden": ankle,
        "toe_off_phase": 0.6342,
        "cache": {"directory": "/tmp/x", "ankle": "hit", "bowden": "miss"},
    }
    text = json.dumps(recorded).encode()
    design = msgspec.json.decode(text, type=ControllerDesign)
    assert isinstance(design, SeaControllerDesign)
    assert json.loads(msgspec.json.encode(design)) == recorded
    assert list(json.loads(msgspec.json.encode(design))) == list(recorded)  # same order
