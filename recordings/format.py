r"""What a biartic session file is: MCAP with JSON messages and JSON-schema schemas.

One channel per bus key of the rig, the topic being the key itself:

| topic | schema | one message per | log time |
| --- | --- | --- | --- |
| `biartic/<rig>/telemetry` | `biartic.<sample>` (\*\*) | tick | `t_s` in ns |
| `biartic/<rig>/status` | `biartic.Status` | status received | `seq` x 1 ms in ns |
| `biartic/<rig>/events` | `biartic.Event` | event | `t_s` in ns |
| `biartic/<rig>/params` | `biartic.ParamSet` | parameter set (\*) | its `seq` x 1 ms in ns |
| `biartic/<rig>/security` | `biartic.SecurityEvent` | security event (\*\*\*) | newest `t_s` |

(\*) at the start of the session and after each parameter change.
(\*\*) the rig type's telemetry sample (contract/rig_types.py): `biartic.TelemetrySample`
for the bypass rig, `biartic.RobotSample` for the test robot. The schema's name says how
the telemetry decodes; a reader that knows no sample of that name refuses the file.
(\*\*\*) `contract.access.SecurityEvent`: a wrong operator PIN at a console, an unlock, a
request the router refused. It carries no tick, so it is logged at the tick of the newest
sample written before it; its own `t_ns` is the wall clock where it happened.

Log times are the rig's tick time (ticks since the loop started x 1 ms), so every
channel shares one time axis; publish times are the recorder's wall clock
(`time.time_ns()`) when the message arrived. Telemetry messages carry `seq` as their
MCAP sequence number. Chunks are zstd-compressed and closed at least once a second, so a
file whose writer died keeps everything up to its last closed chunk (`recover`).

Metadata records:
- `biartic.session` at the start: rig, software versions, the UTC start time, the start
  parameters as JSON, the user's mass, the session mode (`auto`, `manual`,
  `continuous` or `simulated`), and `toe_off_phase` (the normative toe-off at the start's
  gait speed, which the stride metrics use to tell swing from telemetry alone; written
  in full, as the shortest text that reads back as the same float, so that a report
  tells swing exactly as the run that wrote the file did), and `rig_type` for every rig
  type but the bypass rig (a file without it is the bypass rig's, as every older one is);
- `biartic.notes`: the operator's notes, written whenever they change and again at
  the end (the newest record counts);
- `biartic.result` at the end: samples, first and last seq, gaps and missing ticks,
  how the session ended.
The attachment `controller_design.json` holds the server's controller design (gains and
bandwidths) as the server reported it at the start.
Dataflow position: the contract between the recorder, replay, report and other tools.
"""

from __future__ import annotations

import json
from typing import Any, Protocol

import msgspec

from contract.access import SecurityEvent
from contract.messages import Event, ParamInfo, Status, TelemetrySample
from contract.rig_types import DEFAULT_RIG_TYPE, SAMPLE_TYPES, rig_type_name, sample_type
from contract.schemas import json_schema as contract_schema

PROFILE = "biartic"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
SESSION_METADATA = "biartic.session"
RIG_TYPE_KEY = "rig_type"
"""The key of `biartic.session` that names the rig type; absent: the bypass rig."""
NOTES_METADATA = "biartic.notes"
RESULT_METADATA = "biartic.result"
DESIGN_ATTACHMENT = "controller_design.json"
FILE_SUFFIX = ".mcap"
FLUSH_PERIOD_S = 1.0
"""A chunk is closed (and the file synced) at least this often: what a crash can lose."""


class ParamSet(msgspec.Struct, frozen=True, kw_only=True):
    """Every parameter as the server's params queryable replies, and the tick it held from."""

    seq: int
    params: dict[str, ParamInfo]


CHANNELS: dict[str, type[msgspec.Struct]] = {
    "telemetry": TelemetrySample,
    "status": Status,
    "events": Event,
    "params": ParamSet,
    "security": SecurityEvent,
}
"""The leaf of each topic (biartic/<rig>/<leaf>) and the declaration of its messages, for
the bypass rig; `channels(rig_type)` for any rig type."""


class TickSample(Protocol):
    """What every rig type's telemetry sample has: its tick number and time."""

    @property
    def seq(self) -> int: ...

    @property
    def t_s(self) -> float: ...


def channels(rig_type: str = DEFAULT_RIG_TYPE) -> dict[str, type[Any]]:
    """The channels of a rig type's session: telemetry is its sample, the rest as CHANNELS."""
    return {**CHANNELS, "telemetry": sample_type(rig_type)}


def topic(rig: str, leaf: str) -> str:
    return f"biartic/{rig}/{leaf}"


def schema_name(leaf: str, rig_type: str = DEFAULT_RIG_TYPE) -> str:
    return f"biartic.{channels(rig_type)[leaf].__name__}"


def json_schema(leaf: str, rig_type: str = DEFAULT_RIG_TYPE) -> bytes:
    """The JSON schema of a channel's messages, generated from their declaration.

    Numbers may also be null: JSON has no NaN, and a non-finite reading is sent as null.
    """
    schema = contract_schema(channels(rig_type)[leaf], nullable_numbers=True)
    return json.dumps(schema, sort_keys=True).encode()


def telemetry_schemas() -> dict[str, str]:
    """The telemetry channel's schema name of each rig type, to the rig type."""
    return {f"biartic.{struct.__name__}": name for name, struct in SAMPLE_TYPES.items()}


def rig_type_of_schema(name: str) -> str | None:
    """The rig type whose telemetry a schema of this name carries; None if no rig type's."""
    return telemetry_schemas().get(name)


def session_rig_type(session_metadata: dict[str, str]) -> str:
    """The rig type a `biartic.session` record names (the bypass rig without one);
    UnknownRigTypeError for a name contract/rig_types.py does not know."""
    return rig_type_name(session_metadata.get(RIG_TYPE_KEY, DEFAULT_RIG_TYPE))


def tick_ns(t_s: float) -> int:
    """A tick time in s as an MCAP log time in ns (never negative)."""
    return max(round(t_s * 1e9), 0)
