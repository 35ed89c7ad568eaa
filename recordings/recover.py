"""Make a session file whose writer died whole again: every record up to the cut, indexed.

The records of the damaged file are copied in order into a new file (schemas, channels,
messages, metadata, attachments), a `biartic.result` record saying it was recovered and
what it holds is added if the writer never wrote one, and the new file gets the summary
the old one lacks. The original is left as it was.
Dataflow position: between a crashed recorder's file and replay, report and other tools.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Header, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from recordings.format import PROFILE, RESULT_METADATA
from recordings.session_reader import SessionFileError, TruncatedFileError, iter_records


@dataclass(frozen=True, slots=True)
class Recovered:
    path: Path
    messages: int
    cut: str
    """Why the original was incomplete; empty if it was complete already."""


def recovered_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}.recovered{path.suffix}")


class _Copy:
    """The records of one file into a new writer, ids mapped, messages counted."""

    def __init__(self, path: Path, writer: Writer) -> None:
        self.path, self.writer = path, writer
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}
        self.messages = 0
        self.started = False
        self.has_result = False

    def add(self, record: McapRecord) -> None:
        w = self.writer
        if isinstance(record, Header):
            if record.profile != PROFILE:
                raise SessionFileError(self.path, f"not a biartic session ({record.profile!r})")
            w.start(profile=record.profile, library=record.library)
            self.started = True
        elif not self.started:
            raise SessionFileError(self.path, "not a biartic session (no MCAP header)")
        elif isinstance(record, Schema):
            self.schemas[record.id] = w.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            schema = self.schemas[record.schema_id]
            self.channels[record.id] = w.register_channel(
                record.topic, record.message_encoding, schema, dict(record.metadata)
            )
        elif isinstance(record, Message):
            channel = self.channels[record.channel_id]
            w.add_message(
                channel, record.log_time, record.data, record.publish_time, record.sequence
            )
            self.messages += 1
        elif isinstance(record, Metadata):
            self.has_result = self.has_result or record.name == RESULT_METADATA
            w.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            w.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )


def recover(path: Path, out: Path | None = None) -> Recovered:
    """Copy what `path` holds into `out` (default: NAME.recovered.mcap beside it)."""
    target = out or recovered_path(path)
    if target.exists():
        raise SessionFileError(target, "exists already; remove it or choose --out")
    try:
        stream = target.open("xb")
    except OSError as error:
        raise SessionFileError(target, error.strerror or str(error)) from None
    with stream:
        copy = _Copy(path, Writer(stream, compression=CompressionType.ZSTD))
        cut = ""
        try:
            for record in iter_records(path):
                copy.add(record)
        except TruncatedFileError as error:
            cut = error.problem
        if not copy.started:
            raise SessionFileError(path, "not a biartic session (no MCAP header)")
        if not copy.has_result:
            ended = f"recovered from {path.name} ({cut or 'complete'})"
            copy.writer.add_metadata(
                RESULT_METADATA, {"ended": ended, "messages": str(copy.messages)}
            )
        copy.writer.finish()  # type: ignore[no-untyped-call]
    return Recovered(target, copy.messages, cut)
