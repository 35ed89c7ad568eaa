"""viser's websocket frames, decoded: what the console sent to a browser, and when.

Used by bench/console_cost.py to count bytes by message kind and to find the tick time
of each plot update. Dataflow position: the bench, beside the browser.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
import zstandard

PLOT_KIND = "GuiUpdateMessage `data` of GuiUplotMessage"
"""The kind under which plot data is counted."""

# viser frames ----------------------------------------------------------------------------
# The layout of viser.infra._infra._message_producer (viser 1.1.1): [8 bytes] size of the
# msgpack map, [8 bytes] its zstd size (both uint64 little-endian), the zstd-compressed
# msgpack {"messages", "timestampSec", "binaryBufferLengths"}, then each numpy array's raw
# bytes, aligned to 8 from the frame's start. An array in a message stands as a
# reference {"__binary_index": i, "dtype": "<f8"} to its raw bytes.

_HEADER_BYTES = 16


class _Window(msgspec.Struct):
    messages: list[dict[str, Any]]
    timestampSec: float
    binaryBufferLengths: list[int]


@dataclass(frozen=True, slots=True)
class Frame:
    messages: list[dict[str, Any]]
    """The messages as viser sent them, each array reference replaced by the array."""
    sent_s: float
    """`timestampSec`."""
    shares_bytes: list[float]
    """The frame's bytes by message: its arrays exactly, the header and the compressed
    msgpack in proportion to each message's own msgpack size."""


def _resolve(value: Any, buffers: Sequence[memoryview], used: list[int]) -> Any:
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            index = int(value["__binary_index"])
            used.append(buffers[index].nbytes)
            return np.frombuffer(buffers[index], dtype=np.dtype(value["dtype"]))
        return {key: _resolve(item, buffers, used) for key, item in value.items()}
    if isinstance(value, list):
        return [_resolve(item, buffers, used) for item in value]
    return value


def decode_frame(frame: bytes) -> Frame:
    """One server-to-browser websocket frame of viser; ValueError if it is not one."""
    if len(frame) < _HEADER_BYTES:
        raise ValueError(f"a frame of {len(frame)} B is shorter than its header")
    inner_size = int.from_bytes(frame[0:8], "little")
    end = _HEADER_BYTES + int.from_bytes(frame[8:16], "little")
    if end > len(frame):
        raise ValueError(f"the compressed part ends at {end} B, after the frame's {len(frame)}")
    try:
        inner = zstandard.ZstdDecompressor().decompress(frame[16:end], max_output_size=inner_size)
        window = msgspec.msgpack.decode(inner, type=_Window)
    except (zstandard.ZstdError, msgspec.DecodeError, msgspec.ValidationError) as error:
        raise ValueError(f"not a viser frame: {error}") from None
    if len(inner) != inner_size:
        raise ValueError(f"the msgpack part is {len(inner)} B, the header says {inner_size}")
    view, buffers, offset = memoryview(frame), [], end
    for length in window.binaryBufferLengths:
        offset += -offset % 8
        if offset + length > len(frame):
            raise ValueError("a binary buffer runs past the frame's end")
        buffers.append(view[offset : offset + length])
        offset += length
    if offset != len(frame):
        raise ValueError(f"{len(frame) - offset} B after the last binary buffer")
    messages, binary = [], []
    for raw in window.messages:
        used: list[int] = []
        messages.append(_resolve(raw, buffers, used))
        binary.append(sum(used))
    sizes = [len(msgspec.msgpack.encode(raw)) for raw in window.messages]
    rest = len(frame) - sum(binary)
    total = sum(sizes) or 1
    shares = [b + rest * size / total for b, size in zip(binary, sizes, strict=True)]
    return Frame(messages, window.timestampSec, shares)


@dataclass(frozen=True, slots=True)
class FrameContents:
    sent_s: float
    """`timestampSec`: the console's `time.perf_counter()` when viser packed the frame."""
    kinds: list[tuple[str, float]]
    """(kind, bytes) of each message, the bytes as in `Frame.shares_bytes`."""
    plot_t_s: list[float]
    """The newest t_s of each uplot `data` update in the frame."""
    plot_dtypes: set[str]
    """Of the arrays of those updates, as sent."""


class FrameReader:
    """Reads a page's frames in order, remembering each GUI component's kind by uuid."""

    def __init__(self) -> None:
        self.components: dict[str, str] = {}
        """uuid: the type of the message that created the component."""

    def kind(self, message: Mapping[str, Any]) -> str:
        name = str(message.get("type", "?"))
        updates = message.get("updates")
        if not isinstance(updates, dict):
            return name
        keys = ", ".join(sorted(updates))
        if name == "GuiUpdateMessage":
            component = self.components.get(str(message.get("uuid")), "an unknown component")
            return f"{name} `{keys}` of {component}"
        return f"{name} `{keys}`"

    def read(self, frame: bytes) -> FrameContents:
        decoded = decode_frame(frame)
        contents = FrameContents(decoded.sent_s, [], [], set())
        for message, share in zip(decoded.messages, decoded.shares_bytes, strict=True):
            name = message.get("type")
            if isinstance(name, str) and name.startswith("Gui") and "props" in message:
                self.components[str(message.get("uuid"))] = name
            kind = self.kind(message)
            contents.kinds.append((kind, share))
            data = message["updates"]["data"] if kind == PLOT_KIND else ()
            if data and len(data[0]):
                contents.plot_t_s.append(float(np.max(data[0])))
                contents.plot_dtypes.update(array.dtype.str for array in data)
        return contents
