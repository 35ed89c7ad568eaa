"""The rig types a biartic bus carries, and the telemetry sample each one publishes.

A rig type is named once in RIG.toml (`[rig] type`), said by the rig's status
(`Status.rig_type`) and description (`RigDescription.rig_type`), and decides the shape
of every sample on `biartic/<rig>/telemetry`. Clients that know only the contract (the
console, the recorder, replay, the report) look the sample type up here; the server's
side of a rig type (its loop, backends, parameters and safety) is registered in
server/rig_types.py. docs/rig-types.md says how to add one.
Dataflow position: the contract, between every rig type and every client.
"""

from __future__ import annotations

from typing import Any

import msgspec

from contract.description import LEGACY_RIG_TYPES
from contract.description import RIG_TYPE as BYPASS
from contract.messages import TelemetrySample
from contract.testrobot import RIG_TYPE as TESTROBOT
from contract.testrobot import RobotSample

SAMPLE_TYPES: dict[str, type[Any]] = {
    BYPASS: TelemetrySample,
    TESTROBOT: RobotSample,
}
"""Each rig type's telemetry sample: one line per rig type."""

DEFAULT_RIG_TYPE = BYPASS


class UnknownRigTypeError(ValueError):
    """A rig type no registry line names."""

    def __init__(self, rig_type: str) -> None:
        super().__init__(
            f"rig type {rig_type!r} is not one of {', '.join(repr(t) for t in SAMPLE_TYPES)}"
        )
        self.rig_type = rig_type


def rig_type_name(rig_type: str) -> str:
    """Today's name of a rig type (older names mapped); UnknownRigTypeError if none."""
    name = LEGACY_RIG_TYPES.get(rig_type, rig_type)
    if name not in SAMPLE_TYPES:
        raise UnknownRigTypeError(rig_type)
    return name


def sample_type(rig_type: str) -> type[Any]:
    """The telemetry sample of a rig type; UnknownRigTypeError if none."""
    return SAMPLE_TYPES[rig_type_name(rig_type)]


def sample_fields(rig_type: str) -> tuple[str, ...]:
    """The sample's fields in declaration order (the telemetry ring's columns)."""
    fields: tuple[str, ...] = sample_type(rig_type).__struct_fields__
    return fields


_NAN = float("nan")
_DECODERS: dict[type[Any], msgspec.json.Decoder[Any]] = {}


def decode_samples(payload: bytes, rig_type: str) -> list[Any]:
    """The samples of one telemetry message of a rig type (a JSON array of samples).

    A non-finite reading is sent as null and comes back as NaN, as in
    `contract.messages.decode_telemetry`. Raises msgspec.ValidationError or DecodeError
    for anything that is not this rig type's telemetry.
    """
    struct = sample_type(rig_type)
    decoder = _DECODERS.get(struct)
    if decoder is None:
        decoder = _DECODERS[struct] = msgspec.json.Decoder(list[struct])  # type: ignore[valid-type]
    try:
        samples: list[Any] = decoder.decode(payload)
        return samples
    except msgspec.ValidationError:
        pass
    rows = msgspec.json.decode(payload)
    if not isinstance(rows, list):
        raise msgspec.ValidationError("telemetry must be a JSON array of samples")
    return [
        msgspec.convert(
            {k: _NAN if v is None else v for k, v in row.items()} if isinstance(row, dict) else row,
            struct,
        )
        for row in rows
    ]
