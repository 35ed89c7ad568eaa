"""A session read back, indexed by tick for the replay: events, statuses, markers.

`Recording` answers what the replay needs at a given sample: where its events start
(`first_event_from`) and the `Status` to publish (`status_at`): the recorded status
nearest before the playhead (the first one if the playhead is before it), renamed to
the replay's rig, carrying `Status.replay` and the file's rig type (so a console draws
the rig the file was recorded on); a file without statuses gets a minimal one, its
state from the newest event and its parameters from the newest parameter set.
Pure: no bus, no clock.
Dataflow position: between recordings/session_reader.py and recordings/replay.py.
"""

from __future__ import annotations

from bisect import bisect_right

import msgspec

from contract.messages import LoopTiming, ParamInfo, ReplayInfo, Status
from contract.states import RigState
from recordings.format import SESSION_METADATA, TickSample
from recordings.session_reader import Session

_NO_TIMING = LoopTiming(
    ticks=0,
    lateness_p50_us=0.0,
    lateness_p99_us=0.0,
    lateness_max_us=0.0,
    overruns=0,
    compute_p99_us=0.0,
)


class Recording:
    """The samples, events, statuses and parameter sets of one session, by tick."""

    def __init__(self, session: Session) -> None:
        if not session.samples:
            raise ValueError(f"{session.path}: no telemetry to replay")
        self.name = session.path.name
        self.rig = session.rig
        """The rig the file was recorded on."""
        self.rig_type = session.rig_type
        """Its rig type, whose samples `samples` are."""
        self.samples: list[TickSample] = session.samples
        by_seq = sorted(session.events, key=lambda event: event.seq)  # stable: file order
        self.events = by_seq
        self._event_seqs = [event.seq for event in by_seq]
        self._statuses = sorted(session.statuses, key=lambda status: status.seq)
        self._status_seqs = [status.seq for status in self._statuses]
        self._params = sorted(session.params, key=lambda params: params.seq)
        self._params_seqs = [params.seq for params in self._params]
        self.server_version = session.metadata.get(SESSION_METADATA, {}).get("server_version", "")
        self.markers = [(event.t_s, event.detail) for event in by_seq if event.kind == "marker"]
        """(t_s, text) of every marker event."""

    @property
    def duration_s(self) -> float:
        return self.samples[-1].t_s - self.samples[0].t_s

    def first_event_from(self, index: int) -> int:
        """The index of the first event published with sample `index` or later.

        An event goes out with the first sample whose seq is not older than its own, so
        events between two samples (in a gap of the recording) go with the later one.
        """
        if index == 0:
            return 0
        return bisect_right(self._event_seqs, self.samples[index - 1].seq)

    def state_at(self, seq: int) -> RigState:
        """The rig's state after the newest event at or before `seq` (idle before any)."""
        for event in reversed(self.events[: bisect_right(self._event_seqs, seq)]):
            if event.state:
                return event.state
        return RigState.IDLE

    def params_at(self, seq: int) -> dict[str, ParamInfo]:
        """The newest parameter set at or before `seq` (the first one before any)."""
        if not self._params:
            return {}
        return self._params[max(bisect_right(self._params_seqs, seq) - 1, 0)].params

    def status_at(self, index: int, rig: str, info: ReplayInfo) -> Status:
        """What the replay publishes as the status at sample `index`, renamed to `rig`."""
        sample = self.samples[index]
        if self._statuses:
            recorded = self._statuses[max(bisect_right(self._status_seqs, sample.seq) - 1, 0)]
            return msgspec.structs.replace(
                recorded, rig=rig, seq=sample.seq, replay=info, rig_type=self.rig_type
            )
        return Status(
            rig=rig,
            server_version=self.server_version,
            state=self.state_at(sample.seq),
            faults=[],
            params=self.params_at(sample.seq),
            seq=sample.seq,
            uptime_s=sample.t_s,
            loop_last_second=_NO_TIMING,
            loop_since_start=_NO_TIMING,
            realtime={},
            drivers={"kind": "replay"},
            telemetry_dropped=0,
            consoles=0,
            deadman_timeout_s=None,
            replay=info,
            rig_type=self.rig_type,
        )
