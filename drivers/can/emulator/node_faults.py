"""The faults an emulated node can be told to show, as `biartic emulate --fault` names them.

| fault | a drive | a sensor node |
| --- | --- | --- |
| silent | sends nothing (it still receives and acts) | sends nothing |
| emcy | goes to FAULT with an EMCY frame | sends one error frame, then nothing |
| stuck | its TPDOs repeat their last content | repeats its last frame |
| nan | refused: a drive's PDOs carry integers only | sends NaN, or its codec's out-of-range frame |
| bus-off | neither sends nor receives; acts per 0x6007 | sends nothing |

For bus-off the node calls its owner's `on_bus_off` hook, which reports the bus error.
NONE clears the present fault (a drive already in FAULT stays there until reset).
Dataflow position: the emulator's fault schedule, applied to one node.
"""

from __future__ import annotations

from enum import StrEnum


class NodeFault(StrEnum):
    NONE = "none"
    SILENT = "silent"
    EMCY = "emcy"
    STUCK = "stuck"
    NAN = "nan"
    BUS_OFF = "bus-off"
