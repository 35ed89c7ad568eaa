"""A session file read back: every record in file order, also from a file cut short.

`read_session` streams the file from its start instead of trusting its summary, so a
file whose writer died (no summary, a half-written last chunk) reads up to its last
whole chunk, and says so (`complete`, `problem`). A file that is not MCAP, not a
biartic session or corrupt within gets `SessionFileError` naming the file and the
problem. `iter_records` is the same walk for tools that copy records (recover).
Dataflow position: the start of replay, report and recover.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from contract.messages import Event, Status, TelemetrySample, decode_telemetry
from recordings.format import CHANNELS, DESIGN_ATTACHMENT, PROFILE, ParamSet


class SessionFileError(ValueError):
    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


@dataclass(slots=True)
class Session:
    path: Path
    rig: str = ""
    samples: list[TelemetrySample] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    params: list[ParamSet] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """The newest record of each name."""
    design: dict[str, object] | None = None
    complete: bool = False
    """The file ends with its footer: the writer closed it."""
    problem: str = ""
    """Why the file is not complete, if it is not."""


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
    seen_header = False
    try:
        for record in iter_records(path, progress):
            if isinstance(record, Header):
                seen_header = True
                if record.profile != PROFILE:
                    raise SessionFileError(
                        path, f"not a biartic session (MCAP profile {record.profile!r})"
                    )
            elif isinstance(record, Schema | DataEnd):
                continue
            elif isinstance(record, Channel):
                channels[record.id] = _leaf(path, record.topic, session)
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
    return session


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
            session.samples.extend(decode_telemetry(b"[" + record.data + b"]"))
        elif leaf == "status":
            session.statuses.append(msgspec.json.decode(record.data, type=Status))
        elif leaf == "events":
            session.events.append(msgspec.json.decode(record.data, type=Event))
        else:
            session.params.append(msgspec.json.decode(record.data, type=ParamSet))
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        raise SessionFileError(path, f"a {leaf} message does not decode: {error}") from None


def _json_object(path: Path, data: bytes) -> dict[str, object]:
    try:
        value = json.loads(data)
    except ValueError as error:
        raise SessionFileError(path, f"{DESIGN_ATTACHMENT} is not JSON ({error})") from None
    if not isinstance(value, dict):
        raise SessionFileError(path, f"{DESIGN_ATTACHMENT} is not a JSON object")
    return value
