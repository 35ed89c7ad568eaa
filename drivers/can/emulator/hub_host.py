"""The hubs of the device emulator's channels, in a child process of the emulator.

    python -m drivers.can.emulator.hub_host CHANNEL...

Why a process of their own: every frame the emulator sends wakes the hub that relays
it. In the emulator's process the relay thread then takes the GIL from the emulator on
every send, and a woken hub process preempts the emulator on its CPU; either way one
SYNC's eight answers cost 30-40 us each instead of 3. So the hubs run here, under
SCHED_BATCH (a woken batch task does not preempt the task that woke it), and relay a
cycle's answers in one go once the emulator waits again.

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
    with contextlib.suppress(OSError):  # an older kernel or a policy that refuses it
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))  # threads inherit it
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
