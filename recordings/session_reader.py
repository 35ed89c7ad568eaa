"""A session file read back: every record in file order, also from a file cut short.

`read_session` streams the file from its start instead of trusting its summary, so a
file whose writer died (no summary, a half-written last chunk) reads up to its last
whole chunk, and says so (`complete`, `problem`). A file that is not MCAP, not a
biartic session or corrupt within gets `SessionFileError` naming the file and the
problem. The telemetry decodes as the sample its schema names (`biartic.TelemetrySample`,
`biartic.RobotSample`, ..., contract/rig_types.py), which is the session's rig type; a
schema that names no rig type's sample, or one that disagrees with the rig type of the
file's metadata, is a SessionFileError naming it. Older files (no rig type) are the
bypass rig's. `iter_records` is the same walk for tools that copy records (recover).
Dataflow position: the start of replay, report and recover.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import msgspec
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from contract.access import SecurityEvent
from contract.messages import Event, Status
from contract.rig_types import DEFAULT_RIG_TYPE, UnknownRigTypeError, decode_samples
from recordings.format import (
    CHANNELS,
    DESIGN_ATTACHMENT,
    PROFILE,
    SESSION_METADATA,
    ParamSet,
    rig_type_of_schema,
    session_rig_type,
    telemetry_schemas,
)

S = TypeVar("S")


class SessionFileError(ValueError):
    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


@dataclass(slots=True)
class Session:
    path: Path
    rig: str = ""
    rig_type: str = DEFAULT_RIG_TYPE
    """Whose telemetry this is (contract/rig_types.py); older files: the bypass rig."""
    samples: list[Any] = field(default_factory=list)
    """The telemetry, samples of `sample_type(rig_type)`; `samples_of` gives them typed."""
    statuses: list[Status] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    params: list[ParamSet] = field(default_factory=list)
    security: list[SecurityEvent] = field(default_factory=list)
    """Wrong PINs, unlocks, refusals while the session was open (older files: none)."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """The newest record of each name."""
    design: dict[str, object] | None = None
    complete: bool = False
    """The file ends with its footer: the writer closed it."""
    problem: str = ""
    """Why the file is not complete, if it is not."""

    def samples_of(self, kind: type[S]) -> list[S]:
        """The telemetry as `kind`; ValueError if the session's samples are another's."""
        if self.samples and not isinstance(self.samples[0], kind):
            raise ValueError(
                f"{self.path}: a session of rig type {self.rig_type!r}, whose telemetry is "
                f"{type(self.samples[0]).__name__}, not {kind.__name__}"
            )
        return self.samples


def iter_records(
    path: Path, progress: Callable[[float], None] | None = None
) -> Iterator[McapRecord]:
    """Every record in file order; a file cut short ends at its last whole record.

    Raises SessionFileError for a file that is not MCAP or is corrupt within a record
    that is whole (a CRC mismatch); `TruncatedFileError` is raised at the end of a file cut
    short, after everything before the cut was yielded.
    """
    try:
        size = os.path.getsize(path)
        stream = path.open("rb")
    except OSError as error:
        raise SessionFileError(path, error.strerror or str(error)) from None
    with stream:
        reader = StreamReader(stream, validate_crcs=True)
        records = reader.records
        first = True
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except McapError as error:
                if first:
                    raise SessionFileError(path, f"not an MCAP file ({error})") from None
                if type(error).__name__ == "EndOfFile":
                    raise TruncatedFileError(path, "the file ends inside a record") from None
                raise SessionFileError(path, f"corrupt: {error}") from None
            except (ValueError, struct.error) as error:
                raise TruncatedFileError(
                    path, f"the file ends in a damaged record ({error})"
                ) from None
            first = False
            yield record
            if progress is not None and size:
                progress(min(stream.tell() / size, 1.0))


class TruncatedFileError(SessionFileError):
    """The file stops before its footer; everything before the cut was read."""


def read_session(path: Path, progress: Callable[[float], None] | None = None) -> Session:
    session = Session(path)
    channels: dict[int, str] = {}
    schemas: dict[int, str] = {}
    seen_header = False
    try:
        for record in iter_records(path, progress):
            if isinstance(record, Header):
                seen_header = True
                if record.profile != PROFILE:
                    raise SessionFileError(
                        path, f"not a biartic session (MCAP profile {record.profile!r})"
                    )
            elif isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = _add_channel(session, record, schemas)
            elif isinstance(record, Message):
                _add_message(session, channels, record, path)
            elif isinstance(record, Metadata):
                session.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment) and record.name == DESIGN_ATTACHMENT:
                session.design = _json_object(path, record.data)
            elif isinstance(record, Footer):
                session.complete = True
    except TruncatedFileError as cut:
        session.problem = cut.problem
    if not seen_header:
        raise SessionFileError(path, "not a biartic session (no MCAP header)")
    if not session.complete and not session.problem:
        session.problem = "the file ends before its footer"
    _check_rig_type(session, "telemetry" in channels.values())
    return session


def _add_channel(session: Session, record: Channel, schemas: dict[int, str]) -> str:
    """The channel's leaf; the telemetry's schema sets the session's rig type."""
    leaf = _leaf(session.path, record.topic, session)
    if leaf == "telemetry":
        session.rig_type = _telemetry_rig_type(session.path, schemas.get(record.schema_id))
    return leaf


def _telemetry_rig_type(path: Path, schema: str | None) -> str:
    if schema is None:
        raise SessionFileError(path, "the telemetry channel has no schema")
    rig_type = rig_type_of_schema(schema)
    if rig_type is None:
        known = ", ".join(repr(name) for name in telemetry_schemas())
        raise SessionFileError(
            path, f"the telemetry schema {schema!r} is no known sample type (known: {known})"
        )
    return rig_type


def _check_rig_type(session: Session, has_telemetry: bool) -> None:
    """The metadata's rig type is the telemetry's (or, without telemetry, the session's)."""
    start = session.metadata.get(SESSION_METADATA)
    if start is None:
        return  # a file cut before its metadata: the telemetry's schema alone says it
    try:
        named = session_rig_type(start)
    except UnknownRigTypeError as error:
        raise SessionFileError(session.path, f"{SESSION_METADATA}: {error}") from None
    if not has_telemetry:
        session.rig_type = named
    elif named != session.rig_type:
        raise SessionFileError(
            session.path,
            f"{SESSION_METADATA} says rig type {named!r}, but the telemetry is "
            f"{session.rig_type!r}'s",
        )


def _leaf(path: Path, topic: str, session: Session) -> str:
    parts = topic.split("/")
    if len(parts) != 3 or parts[0] != "biartic" or parts[2] not in CHANNELS:
        raise SessionFileError(path, f"not a biartic session (channel {topic!r})")
    session.rig = parts[1]
    return parts[2]


def _add_message(session: Session, channels: dict[int, str], record: Message, path: Path) -> None:
    leaf = channels.get(record.channel_id)
    if leaf is None:
        raise SessionFileError(path, f"a message on unknown channel {record.channel_id}")
    try:
        if leaf == "telemetry":
            session.samples.extend(decode_samples(b"[" + record.data + b"]", session.rig_type))
        elif leaf == "status":
            session.statuses.append(msgspec.json.decode(record.data, type=Status))
        elif leaf == "events":
            session.events.append(msgspec.json.decode(record.data, type=Event))
        elif leaf == "security":
            session.security.append(msgspec.json.decode(record.data, type=SecurityEvent))
        else:
            session.params.append(msgspec.json.decode(record.data, type=ParamSet))
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        where = f" (seq {record.sequence})" if leaf == "telemetry" else ""
        raise SessionFileError(path, f"a {leaf} message{where} does not decode: {error}") from None


def _json_object(path: Path, data: bytes) -> dict[str, object]:
    try:
        value = json.loads(data)
    except ValueError as error:
        raise SessionFileError(path, f"{DESIGN_ATTACHMENT} is not JSON ({error})") from None
    if not isinstance(value, dict):
        raise SessionFileError(path, f"{DESIGN_ATTACHMENT} is not a JSON object")
    return value
