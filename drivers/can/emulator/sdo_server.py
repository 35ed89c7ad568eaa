"""The SDO server of an emulated node: expedited and segmented upload and download.

One transfer at a time, as on a drive: a request arrives on 0x600 + id, the answer
goes out on 0x580 + id. Block transfer is not offered (a client that asks gets
COMMAND_UNKNOWN and falls back, as canopen's does). A segmented transfer that stalls
for longer than `timeout_ns` is aborted with TIMEOUT. Dataflow position: the emulated
drive's configuration path; the master uses it at bring-up, never in the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum

from drivers.can.emulator.object_dictionary import ObjectDictionary, SdoAbortCode, SdoAbortError

_SEGMENT_BYTES = 7


class _Transfer(Enum):
    IDLE = "idle"
    DOWNLOAD = "download"
    UPLOAD = "upload"


class SdoServer:
    """Answers SDO requests from the object dictionary; `respond` gets 8 data bytes."""

    def __init__(
        self,
        od: ObjectDictionary,
        respond: Callable[[bytes], None],
        timeout_ns: int = 1_000_000_000,
    ) -> None:
        self._od = od
        self._respond = respond
        self._timeout_ns = timeout_ns
        self._transfer = _Transfer.IDLE
        self._index = 0
        self._subindex = 0
        self._toggle = 0
        self._buffer = bytearray()
        self._size: int | None = None
        self._offset = 0
        self._last_ns = 0

    def reset(self) -> None:
        """Forget a transfer in progress (an NMT reset)."""
        self._transfer = _Transfer.IDLE
        self._buffer = bytearray()

    def on_request(self, data: bytes, now_ns: int) -> None:
        if len(data) != 8:
            return  # a drive ignores a malformed request; the client times out
        self._last_ns = now_ns
        command = data[0] >> 5
        try:
            if command == 1:
                self._initiate_download(data)
            elif command == 0:
                self._download_segment(data)
            elif command == 2:
                self._initiate_upload(data)
            elif command == 3:
                self._upload_segment(data)
            elif command == 4:
                self.reset()  # the client aborted: no answer
            else:
                index = int.from_bytes(data[1:3], "little")
                raise SdoAbortError(
                    SdoAbortCode.COMMAND_UNKNOWN, f"command {command} at 0x{index:04X}"
                )
        except SdoAbortError as abort:
            if command not in (0, 3):  # a segment's abort names its transfer's object
                self._index = int.from_bytes(data[1:3], "little")
                self._subindex = data[3]
            self._abort(abort.code)

    def tick(self, now_ns: int) -> None:
        if self._transfer is not _Transfer.IDLE and now_ns - self._last_ns > self._timeout_ns:
            self._abort(SdoAbortCode.TIMEOUT)

    # downloads (client -> server) -------------------------------------------------------

    def _initiate_download(self, data: bytes) -> None:
        self._transfer = _Transfer.IDLE
        self._index = int.from_bytes(data[1:3], "little")
        self._subindex = data[3]
        expedited = bool(data[0] & 0x02)
        size_indicated = bool(data[0] & 0x01)
        if expedited:
            if size_indicated:
                payload = data[4 : 8 - ((data[0] >> 2) & 0x03)]
            else:  # size unspecified: the object's own size, as CiA 301 allows
                entry = self._od.entry(self._index, self._subindex)
                payload = data[4 : 4 + max(entry.dtype.size, 1)]
            self._od.download(self._index, self._subindex, bytes(payload))
        else:
            entry = self._od.entry(self._index, self._subindex)
            if not entry.access.writable:
                raise SdoAbortError(SdoAbortCode.READ_ONLY, self._where())
            self._size = int.from_bytes(data[4:8], "little") if size_indicated else None
            self._buffer = bytearray()
            self._toggle = 0
            self._transfer = _Transfer.DOWNLOAD
        self._answer(0x60)

    def _download_segment(self, data: bytes) -> None:
        if self._transfer is not _Transfer.DOWNLOAD:
            raise SdoAbortError(SdoAbortCode.COMMAND_UNKNOWN, "download segment outside a transfer")
        toggle = (data[0] >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbortError(SdoAbortCode.TOGGLE_BIT, self._where())
        unused = (data[0] >> 1) & 0x07
        self._buffer += data[1 : 8 - unused]
        last = bool(data[0] & 0x01)
        if last:
            self._transfer = _Transfer.IDLE
            if self._size is not None and self._size != len(self._buffer):
                raise SdoAbortError(SdoAbortCode.LENGTH_MISMATCH, self._where())
            self._od.download(self._index, self._subindex, bytes(self._buffer))
        self._respond(bytes((0x20 | toggle << 4, 0, 0, 0, 0, 0, 0, 0)))
        self._toggle ^= 1

    # uploads (server -> client) ---------------------------------------------------------

    def _initiate_upload(self, data: bytes) -> None:
        self._transfer = _Transfer.IDLE
        self._index = int.from_bytes(data[1:3], "little")
        self._subindex = data[3]
        payload = self._od.upload(self._index, self._subindex)
        if len(payload) <= 4:
            unused = 4 - len(payload)
            self._answer(0x43 | unused << 2, payload.ljust(4, b"\0"))
            return
        self._buffer = bytearray(payload)
        self._offset = 0
        self._toggle = 0
        self._transfer = _Transfer.UPLOAD
        self._answer(0x41, len(payload).to_bytes(4, "little"))

    def _upload_segment(self, data: bytes) -> None:
        if self._transfer is not _Transfer.UPLOAD:
            raise SdoAbortError(SdoAbortCode.COMMAND_UNKNOWN, "upload segment outside a transfer")
        toggle = (data[0] >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbortError(SdoAbortCode.TOGGLE_BIT, self._where())
        chunk = bytes(self._buffer[self._offset : self._offset + _SEGMENT_BYTES])
        self._offset += len(chunk)
        last = self._offset >= len(self._buffer)
        if last:
            self._transfer = _Transfer.IDLE
        head = toggle << 4 | (_SEGMENT_BYTES - len(chunk)) << 1 | int(last)
        self._respond(bytes((head,)) + chunk.ljust(_SEGMENT_BYTES, b"\0"))
        self._toggle ^= 1

    # answers ----------------------------------------------------------------------------

    def _where(self) -> str:
        return f"0x{self._index:04X}:{self._subindex:02X}"

    def _answer(self, head: int, payload: bytes = b"\0\0\0\0") -> None:
        self._respond(
            bytes((head,)) + self._index.to_bytes(2, "little") + bytes((self._subindex,)) + payload
        )

    def _abort(self, code: SdoAbortCode) -> None:
        self.reset()
        self._answer(0x80, code.value.to_bytes(4, "little"))
