"""The hubs of the device emulator's channels, in a child process of the emulator.

    python -m drivers.can.emulator.hub_host CHANNEL...

Why a process of their own: every frame the emulator sends wakes the hub that relays
it, and in the emulator's process the relay thread then takes the GIL from the emulator
on every send: one SYNC's eight answers cost about 40 us each instead of a few (measured
with cProfile at 1 kHz). Here the relay runs beside the emulator, on the other CPU when
one is free. It stays at normal priority: under SCHED_BATCH (no wake-up preemption) the
median answer came sooner, but on a loaded machine the hub was left unscheduled long
enough for a master's queue to it to fill (an abstract socket's queue holds
net.unix.max_dgram_qlen records, 10 here), and a master that cannot send sees a bus
error.

What it says on stdout, one line each: `ready` once every hub is up (or `error ...`
and exit 1), then `joined CHANNEL` when a client of another process than the
emulator's has joined that channel's hub (the master: the emulator switches the drives
on then). It ignores SIGINT and SIGTERM, which are the emulator's to handle, and stops
its hubs and exits when its stdin closes (the emulator closed it, or died).
Dataflow position: the bus between the server and the emulated rig.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

from drivers.can.hub import CanHub
from drivers.can.hub_protocol import HubError

READY = "ready"
JOINED = "joined"
ERROR = "error"

_print_lock = threading.Lock()


def _say(line: str) -> None:
    with _print_lock:
        print(line, flush=True)


def _await_master(hub: CanHub, emulator_pid: int) -> None:
    """Report the first client of another process than the emulator's."""
    wanted = 1
    while True:
        hub.wait_for_clients(wanted, 3600.0)
        clients = hub.clients()
        if any(client.pid != emulator_pid for client in clients):
            _say(f"{JOINED} {hub.channel}")
            return
        wanted = len(clients) + 1


def main(channels: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    emulator_pid = os.getppid()
    hubs: list[CanHub] = []
    try:
        for channel in channels:
            hubs.append(CanHub(channel).start())
    except (HubError, ValueError) as error:
        for hub in hubs:
            hub.stop()
        _say(f"{ERROR} {error}")
        return 1
    for hub in hubs:
        threading.Thread(target=_await_master, args=(hub, emulator_pid), daemon=True).start()
    _say(READY)
    try:
        sys.stdin.buffer.read()  # until EOF
    finally:
        for hub in hubs:
            with contextlib.suppress(HubError):
                hub.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
