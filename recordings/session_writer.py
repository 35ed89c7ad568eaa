"""One session file being written (recordings/format.py says what goes in it).

`SessionWriter` is used from one thread only (the recorder's writer thread, or
`biartic simulate --record`); it never touches the bus. Telemetry arrives as samples of
the session's rig type (contract/rig_types.py), is written one MCAP message per tick,
and gaps in `seq` are counted as they come. A chunk is closed and the file fsynced at
least every `FLUSH_PERIOD_S`, so that a crash loses at most the last second. Every
OSError (disk full, a vanished directory) is raised to the caller, which decides what the
rig's operator is told.
Dataflow position: the recorder's disk side.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import IO

import msgspec
from mcap.writer import CompressionType, Writer

from contract.access import SecurityEvent
from contract.messages import Event, Status
from contract.rig_types import DEFAULT_RIG_TYPE, rig_type_name, sample_type
from recordings.format import (
    CHANNELS,
    DESIGN_ATTACHMENT,
    FILE_SUFFIX,
    FLUSH_PERIOD_S,
    MESSAGE_ENCODING,
    NOTES_METADATA,
    PROFILE,
    RESULT_METADATA,
    RIG_TYPE_KEY,
    SCHEMA_ENCODING,
    SESSION_METADATA,
    ParamSet,
    TickSample,
    json_schema,
    schema_name,
    tick_ns,
    topic,
)

CHUNK_BYTES = 4 * 1024 * 1024
"""Upper bound of a chunk before compression; the one-second flush normally closes it first."""
_LIBRARY = "biartic recordings"


class SessionWriter:
    """An open session file; `close()` writes the summary that makes it indexed."""

    def __init__(
        self,
        path: Path,
        rig: str,
        *,
        software_version: str,
        server_version: str,
        mode: str,
        start_params: dict[str, float],
        user_mass_kg: float,
        design: dict[str, object] | None = None,
        toe_off_phase: float | None = None,
        device_params: str = "",
        rig_type: str = DEFAULT_RIG_TYPE,
    ) -> None:
        """`device_params`: which device-parameter file the controllers were designed
        from, as the status's `drivers.device_params` says ("defaults": none); empty:
        not known. `rig_type` decides the telemetry's sample (UnknownRigTypeError if no
        rig type has that name); the bypass rig's file is as it was before rig types."""
        self.path = path
        self.rig = rig
        self.rig_type = rig_type_name(rig_type)
        self._sample_type = sample_type(self.rig_type)
        self._file: IO[bytes] = path.open("xb")  # never overwrite a session
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=_LIBRARY)
        self._channels: dict[str, int] = {}
        for leaf in CHANNELS:
            schema_id = self._writer.register_schema(
                schema_name(leaf, self.rig_type), SCHEMA_ENCODING, json_schema(leaf, self.rig_type)
            )
            self._channels[leaf] = self._writer.register_channel(
                topic(rig, leaf), MESSAGE_ENCODING, schema_id
            )
        self.started_utc = datetime.now(UTC)
        rig_type_entry = {} if self.rig_type == DEFAULT_RIG_TYPE else {RIG_TYPE_KEY: self.rig_type}
        self._writer.add_metadata(
            SESSION_METADATA,
            {
                "rig": rig,
                "software_version": software_version,
                "server_version": server_version,
                "started_utc": self.started_utc.isoformat(timespec="milliseconds"),
                "start_params": json.dumps(start_params, sort_keys=True),
                "user_mass_kg": f"{user_mass_kg:g}",
                "mode": mode,
                "toe_off_phase": "" if toe_off_phase is None else repr(float(toe_off_phase)),
                "device_params": device_params,
                **rig_type_entry,
            },
        )
        if design is not None:
            now = time.time_ns()
            self._writer.add_attachment(
                now, now, DESIGN_ATTACHMENT, "application/json", json.dumps(design).encode()
            )
        self.samples = 0
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        self.gaps = 0
        self.missing = 0
        self.first_t_s: float | None = None
        self.last_t_s = 0.0
        self._encode = msgspec.json.Encoder().encode
        self._next_flush_s = time.monotonic() + FLUSH_PERIOD_S
        self.bytes_written = 0
        self.sync()

    # messages ---------------------------------------------------------------------------

    def add_samples(self, samples: Sequence[TickSample]) -> None:
        """Samples of the session's rig type (TypeError for another's), in tick order."""
        channel, received = self._channels["telemetry"], time.time_ns()
        for sample in samples:
            if type(sample) is not self._sample_type:
                raise TypeError(
                    f"a {type(sample).__name__} in a session of rig type {self.rig_type!r}, "
                    f"whose telemetry is {self._sample_type.__name__}"
                )
            seq = sample.seq
            last = self.last_seq
            if last is not None and seq <= last:
                continue  # a repeat: every seq once
            if last is not None and seq != last + 1:
                self.gaps += 1
                self.missing += seq - last - 1
            if self.first_seq is None:
                self.first_seq, self.first_t_s = seq, sample.t_s
            self.last_seq, self.last_t_s = seq, sample.t_s
            self._writer.add_message(
                channel,
                log_time=tick_ns(sample.t_s),
                data=self._encode(sample),
                publish_time=received,
                sequence=seq & 0xFFFFFFFF,
            )
            self.samples += 1
        self._maybe_sync()

    def add_status(self, status: Status, period_s: float = 0.001) -> None:
        self._add("status", tick_ns(status.seq * period_s), status)

    def add_event(self, event: Event) -> None:
        self._add("events", tick_ns(event.t_s), event)

    def add_params(self, params: ParamSet, period_s: float = 0.001) -> None:
        self._add("params", tick_ns(params.seq * period_s), params)

    def add_security(self, event: SecurityEvent) -> None:
        """At the newest tick written: a security event has no tick of its own."""
        self._add("security", tick_ns(self.last_t_s), event)

    def set_notes(self, notes: str) -> None:
        self._writer.add_metadata(NOTES_METADATA, {"notes": notes})

    def _add(self, leaf: str, log_time_ns: int, message: msgspec.Struct) -> None:
        self._writer.add_message(
            self._channels[leaf],
            log_time=log_time_ns,
            data=self._encode(message),
            publish_time=time.time_ns(),
        )
        self._maybe_sync()

    # durability -------------------------------------------------------------------------

    @property
    def duration_s(self) -> float:
        return 0.0 if self.first_t_s is None else self.last_t_s - self.first_t_s

    def _maybe_sync(self) -> None:
        if time.monotonic() >= self._next_flush_s:
            self.sync()

    def sync(self) -> None:
        """Close the chunk in progress and put everything on the disk."""
        self._writer.flush()  # type: ignore[no-untyped-call]
        os.fsync(self._file.fileno())
        self.bytes_written = self._file.tell()
        self._next_flush_s = time.monotonic() + FLUSH_PERIOD_S

    def close(self, ended: str, notes: str = "") -> None:
        """Write the result and the summary; the file is then complete and indexed."""
        try:
            if notes:
                self.set_notes(notes)
            self._writer.add_metadata(
                RESULT_METADATA,
                {
                    "samples": str(self.samples),
                    "first_seq": "" if self.first_seq is None else str(self.first_seq),
                    "last_seq": "" if self.last_seq is None else str(self.last_seq),
                    "gaps": str(self.gaps),
                    "missing_ticks": str(self.missing),
                    "ended": ended,
                },
            )
            self._writer.finish()  # type: ignore[no-untyped-call]
            os.fsync(self._file.fileno())
            self.bytes_written = self._file.tell()
        finally:
            self._file.close()

    def abandon(self) -> None:
        """After a write failed: close the file as it is (recoverable up to its last chunk)."""
        with contextlib.suppress(OSError):
            self._file.close()


def new_session_path(directory: Path, rig: str) -> Path:
    """`<rig>_<UTC date-time>.mcap` in `directory`, numbered if that name is taken."""
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    path = directory / f"{rig}_{stamp}{FILE_SUFFIX}"
    n = 2
    while path.exists():
        path = directory / f"{rig}_{stamp}_{n}{FILE_SUFFIX}"
        n += 1
    return path


def why_not_written(error: OSError) -> str:
    """What an operator is told of a failed write."""
    if error.errno == 28:
        return "disk full (no space left on device)"
    return error.strerror or str(error)
