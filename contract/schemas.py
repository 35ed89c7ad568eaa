"""The JSON Schemas of the contract, generated from its declarations.

One implementation for `biartic schema` and the schemas a session file carries
(recordings/format.py): every message and request is a msgspec declaration, and its
schema is msgspec's, with one change for messages: JSON has no NaN, so a non-finite
reading is sent as null and every number of a message may be null.
Dataflow position: beside the contract, for clients written without it.
"""

from __future__ import annotations

from typing import Any

import msgspec

from contract.description import RigDescription
from contract.design import ControllerDesign
from contract.messages import (
    ErrorReply,
    Event,
    ParamInfo,
    ParamsError,
    RecorderStatus,
    ReplayReply,
    Reply,
    Status,
    TelemetrySample,
)
from contract.requests import REQUESTS

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_REF_TEMPLATE = "#/$defs/{name}"

MESSAGES: dict[str, Any] = {
    "TelemetrySample": TelemetrySample,
    "Status": Status,
    "Event": Event,
    "ParamsReply": dict[str, ParamInfo],
    "ParamsError": ParamsError,
    "Reply": Reply,
    "ControllerDesign": ControllerDesign,
    "RigDescription": RigDescription,
    "RecorderStatus": RecorderStatus,
    "ErrorReply": ErrorReply,
    "ReplayReply": ReplayReply,
}
"""Every message a biartic process sends, by name (telemetry is an array of samples)."""


def schema_names() -> list[str]:
    return [*MESSAGES, *REQUESTS]


def json_schema(declared: Any, nullable_numbers: bool = False) -> dict[str, Any]:
    """The self-contained schema of one declaration; numbers also null if asked."""
    schema: dict[str, Any] = msgspec.json.schema(declared)
    return _nullable(schema) if nullable_numbers else schema


def named_schema(name: str) -> dict[str, Any]:
    """The schema of one message or request by its name in `schema_names()`; KeyError."""
    if name in MESSAGES:
        return json_schema(MESSAGES[name], nullable_numbers=True)
    return json_schema(REQUESTS[name])


def schema_document() -> dict[str, Any]:
    """Every message's and request's schema in one document, sharing its `$defs`."""
    messages, message_defs = msgspec.json.schema_components(
        MESSAGES.values(), ref_template=_REF_TEMPLATE
    )
    requests, request_defs = msgspec.json.schema_components(
        REQUESTS.values(), ref_template=_REF_TEMPLATE
    )
    shared = set(message_defs) & set(request_defs)
    if shared:  # a declaration of both kinds would be nullable in one and not the other
        raise ValueError(f"declared as both message and request: {', '.join(sorted(shared))}")
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "messages": dict(zip(MESSAGES, _nullable(list(messages)), strict=True)),
        "requests": dict(zip(REQUESTS, requests, strict=True)),
        "$defs": {**_nullable(message_defs), **request_defs},
    }


def _nullable(node: Any) -> Any:
    if isinstance(node, dict):
        out = {key: _nullable(value) for key, value in node.items()}
        if out.get("type") == "number":
            out["type"] = ["number", "null"]
        return out
    if isinstance(node, list):
        return [_nullable(item) for item in node]
    return node
