"""An emulated cable between two network namespaces: two TAP devices and a process that
carries Ethernet frames between them, losing and delaying them like `tc netem`.

The lab of tests/netns_lab.py joins namespaces by veth pairs and impairs them with
`tc qdisc ... netem` where the kernel has netem (CONFIG_NET_SCH_NETEM). Kernels built
without it (this project's VM among them) still have TUN/TAP, so there the lab joins
namespaces by a pair of TAP devices instead, one end in each, and this process carries
the frames: the stacks on both sides see a real link (ARP, TCP retransmissions, resets)
and the impairment is applied per direction, to the frames leaving a device, as netem
does on a device's egress. Delay with jitter reorders frames, as netem's does.

Run as `python -m tests.netns_wire --pair DEV_A DEV_B [--pair ...]` in the root
namespace. It creates the devices, prints `{"ready": true}` and then takes one JSON
command per line on stdin, answering each with one line on stdout:

    {"dev": "bia-1a2b3c-0a", "loss_ratio": 0.1, "delay_s": 0.1, "jitter_s": 0.02}
    {"stats": true}

It ends when stdin closes (its lab is gone, or the test process died), and the devices,
which live only while their file descriptors are open, vanish with it.
"""

from __future__ import annotations

import argparse
import fcntl
import heapq
import json
import os
import random
import re
import select
import struct
import sys
import time
from dataclasses import dataclass, field

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
FRAME_BYTES_MAX = 65536
QUEUE_FRAMES_MAX = 1000
"""Frames held back per direction before new ones are dropped: netem's default limit."""

_TIME = re.compile(r"^(\d+(?:\.\d+)?)(us|ms|s)$")
_TIME_SCALE_S = {"us": 1e-6, "ms": 1e-3, "s": 1.0}
_PERCENT = re.compile(r"^(\d+(?:\.\d+)?)%$")


@dataclass(frozen=True, slots=True)
class Impairment:
    """What happens to the frames leaving one device: netem's `loss` and `delay`."""

    loss_ratio: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_ratio <= 1.0:
            raise ValueError(f"loss ratio {self.loss_ratio} must be within 0-1")
        if self.delay_s < 0.0 or self.jitter_s < 0.0:
            raise ValueError(f"delay {self.delay_s} s and jitter {self.jitter_s} s must be >= 0")
        if self.jitter_s > self.delay_s:
            raise ValueError(f"jitter {self.jitter_s} s must not exceed the delay {self.delay_s} s")


def _time_s(word: str, spec: str) -> float:
    match = _TIME.match(word)
    if match is None:
        raise ValueError(f"netem {spec!r}: {word!r} is not a time like 100ms, 0.1s or 500us")
    return float(match.group(1)) * _TIME_SCALE_S[match.group(2)]


def parse_netem(spec: str) -> Impairment:
    """The subset of tc-netem's options the lab speaks: `loss P%`, `delay T [J]`, both."""
    words = spec.split()
    if not words:
        raise ValueError("netem spec is empty: give `loss 10%`, `delay 100ms 20ms` or both")
    loss_ratio, delay_s, jitter_s = 0.0, 0.0, 0.0
    index = 0
    while index < len(words):
        option = words[index]
        if option == "loss" and index + 1 < len(words):
            match = _PERCENT.match(words[index + 1])
            if match is None:
                raise ValueError(f"netem {spec!r}: loss takes a percentage like 10%")
            loss_ratio = float(match.group(1)) / 100.0
            index += 2
        elif option == "delay" and index + 1 < len(words):
            delay_s = _time_s(words[index + 1], spec)
            index += 2
            if index < len(words) and _TIME.match(words[index]):
                jitter_s = _time_s(words[index], spec)
                index += 1
        else:
            raise ValueError(
                f"netem {spec!r}: {option!r} is not understood (the lab speaks `loss P%` "
                "and `delay T [J]`)"
            )
    return Impairment(loss_ratio, delay_s, jitter_s)


def open_tap(name: str) -> int:
    """A TAP device `name` in this namespace, alive while the returned descriptor is open."""
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    try:
        fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TAP | IFF_NO_PI))
    except OSError:
        os.close(fd)
        raise
    return fd


@dataclass
class Direction:
    """Frames read from one device and written to its peer."""

    source_fd: int
    target_fd: int
    impairment: Impairment = field(default_factory=Impairment)
    frames_passed: int = 0
    frames_dropped: int = 0
    frames_queued: int = 0


@dataclass(order=True)
class _Held:
    due_s: float
    order: int
    direction: Direction = field(compare=False)
    frame: bytes = field(compare=False)


class Wire:
    """Every cable of one lab, carried by one select loop."""

    def __init__(self, pairs: list[tuple[str, str]], seed: int) -> None:
        self.random = random.Random(seed)
        self.directions: dict[str, Direction] = {}
        self.by_fd: dict[int, Direction] = {}
        self.held: list[_Held] = []
        self.order = 0
        for dev_a, dev_b in pairs:
            fd_a, fd_b = open_tap(dev_a), open_tap(dev_b)
            self.directions[dev_a] = Direction(fd_a, fd_b)
            self.directions[dev_b] = Direction(fd_b, fd_a)
        self.by_fd = {direction.source_fd: direction for direction in self.directions.values()}

    def command(self, line: str) -> dict[str, object]:
        """One command line in, one answer out; a bad command changes nothing."""
        try:
            request = json.loads(line)
            if not isinstance(request, dict):
                raise ValueError("a command is a JSON object")
            if request.get("stats"):
                return {"stats": {dev: self.stats(dev) for dev in self.directions}}
            dev = request.get("dev")
            if dev not in self.directions:
                raise ValueError(f"no device {dev!r} on this wire: {sorted(self.directions)}")
            impairment = Impairment(
                float(request.get("loss_ratio", 0.0)),
                float(request.get("delay_s", 0.0)),
                float(request.get("jitter_s", 0.0)),
            )
        except (ValueError, TypeError) as error:
            return {"error": str(error)}
        self.directions[dev].impairment = impairment
        return {"ok": True}

    def stats(self, dev: str) -> dict[str, int]:
        direction = self.directions[dev]
        return {
            "frames_passed": direction.frames_passed,
            "frames_dropped": direction.frames_dropped,
        }

    def carry(self, direction: Direction, now_s: float) -> None:
        """Every frame waiting on `direction`'s device: dropped, held back or passed on."""
        while True:
            try:
                frame = os.read(direction.source_fd, FRAME_BYTES_MAX)
            except BlockingIOError:
                return
            impairment = direction.impairment
            if impairment.loss_ratio > 0.0 and self.random.random() < impairment.loss_ratio:
                direction.frames_dropped += 1
                continue
            if impairment.delay_s == 0.0 and direction.frames_queued == 0:
                self.write(direction, frame)
                continue
            if direction.frames_queued >= QUEUE_FRAMES_MAX:
                direction.frames_dropped += 1
                continue
            jitter_s = self.random.uniform(-impairment.jitter_s, impairment.jitter_s)
            self.order += 1
            heapq.heappush(
                self.held,
                _Held(now_s + impairment.delay_s + jitter_s, self.order, direction, frame),
            )
            direction.frames_queued += 1

    def write(self, direction: Direction, frame: bytes) -> None:
        try:
            os.write(direction.target_fd, frame)
            direction.frames_passed += 1
        except OSError:
            # The peer device is down (a test set its link down): the frame is lost.
            direction.frames_dropped += 1

    def release(self, now_s: float) -> None:
        while self.held and self.held[0].due_s <= now_s:
            held = heapq.heappop(self.held)
            held.direction.frames_queued -= 1
            self.write(held.direction, held.frame)

    def run(self, commands_fd: int) -> None:
        """Carry frames until `commands_fd` (stdin) closes."""
        pending = b""
        while True:
            now_s = time.monotonic()
            timeout_s = 0.5 if not self.held else max(0.0, self.held[0].due_s - now_s)
            readable, _, _ = select.select([commands_fd, *self.by_fd], [], [], timeout_s)
            now_s = time.monotonic()
            for fd in readable:
                if fd != commands_fd:
                    self.carry(self.by_fd[fd], now_s)
                    continue
                chunk = os.read(commands_fd, 4096)
                if not chunk:
                    return
                pending += chunk
                while b"\n" in pending:
                    line, pending = pending.split(b"\n", 1)
                    answer = self.command(line.decode(errors="replace"))
                    sys.stdout.write(json.dumps(answer) + "\n")
                    sys.stdout.flush()
            self.release(time.monotonic())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pair", nargs=2, action="append", required=True, metavar="DEV")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    try:
        wire = Wire([(a, b) for a, b in args.pair], args.seed)
    except OSError as error:
        sys.stdout.write(json.dumps({"error": f"cannot create TAP devices: {error}"}) + "\n")
        return 1
    sys.stdout.write(json.dumps({"ready": True}) + "\n")
    sys.stdout.flush()
    wire.run(sys.stdin.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
