"""The bus-load arithmetic of drivers/can/bus_load.py against frame lengths counted by hand,
and its start-up check of a config's cycle.

A CAN 2.0A data frame, field by field: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4,
data 8 n, CRC 15, CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7; interframe space
3. Stuff bits fall in SOF..CRC (34 + 8 n bits): after the first five equal bits one
stuff bit, then one more every four bits at most, as the stuff bit starts the next run.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from drivers.can.bus_load import channel_loads, check_cycle, frame_bits, one_bus
from drivers.can.config import CanConfigError, load_can_config

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "rig-emulated.toml"

SYNC_FIELDS = 1 + 11 + 1 + 1 + 1 + 4 + 0 + 15 + 1 + 1 + 1 + 7 + 3
EIGHT_BYTE_FIELDS = 1 + 11 + 1 + 1 + 1 + 4 + 64 + 15 + 1 + 1 + 1 + 7 + 3


def test_a_sync_frame_is_47_bits_and_55_at_worst() -> None:
    assert SYNC_FIELDS == 47
    assert frame_bits(0) == 47
    # 34 stuffable bits: stuff bits after bits 5, 9, 13, 17, 21, 25, 29, 33 -> 8
    assert frame_bits(0, worst_case=True) == 47 + 8


def test_an_eight_byte_frame_is_111_bits_and_135_at_worst() -> None:
    assert EIGHT_BYTE_FIELDS == 111
    assert frame_bits(8) == 111
    # 98 stuffable bits: after bits 5, 9, ..., 97 -> (97 - 5) / 4 + 1 = 24
    assert frame_bits(8, worst_case=True) == 111 + 24


def test_an_extended_frame_has_its_longer_header() -> None:
    # SRR, IDE and 18 more identifier bits: 20 more fixed bits, all of them stuffable
    assert frame_bits(0, extended=True) == 47 + 20
    assert frame_bits(0, worst_case=True, extended=True) == 67 + (54 - 1) // 4


def test_more_than_eight_bytes_is_not_a_can_frame() -> None:
    with pytest.raises(ValueError, match="0 to 8"):
        frame_bits(9)


def test_the_example_rig_needs_its_two_channels() -> None:
    table = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))["can"]
    loads = {load.name: load for load in channel_loads(load_can_config(table, EXAMPLE.parent))}
    drives, sensors = loads["drives"], loads["sensors"]
    # SYNC, 2 x (RPDO1 4 B, TPDO1 6 B, TPDO2 8 B), 3 heartbeats of 55 bits every 10 ms
    assert drives.bits() == pytest.approx(47 + 2 * (79 + 95 + 111) + 3 * 55 / 10)
    # SYNC, three 4-byte frames, the 6-byte IMU frame
    assert sensors.bits() == pytest.approx(47 + 3 * 79 + 95)
    assert drives.capacity_bits == 1000
    both = one_bus(list(loads.values()))
    assert both.bits() == pytest.approx(drives.bits() + sensors.bits() - 47)
    assert drives.share(worst_case=True) < 1.0
    assert sensors.share(worst_case=True) < 1.0
    assert both.share(worst_case=True) > 1.0


def _example_table() -> dict[str, Any]:
    table = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))["can"]
    assert isinstance(table, dict)
    return table


def test_the_example_rigs_cycle_passes_the_start_up_check() -> None:
    check_cycle(load_can_config(_example_table(), EXAMPLE.parent))


def test_sensors_on_the_drives_channel_are_refused_naming_the_budget() -> None:
    """On one bus the answers take 791 us after SYNC, more than the 500 us budget."""
    table = _example_table()
    table["sensors"]["channel"] = "drives"
    del table["channels"]["sensors"]
    config = load_can_config(table, EXAMPLE.parent)
    with pytest.raises(CanConfigError, match=r"can.master.drain_budget_us: 500 us is shorter") as e:
        check_cycle(config)
    assert "channel 'drives'" in str(e.value)
    table["master"]["drain_budget_us"] = 850  # the lab's choice: it fits without stuffing
    check_cycle(load_can_config(table, EXAMPLE.parent))


def test_a_channel_too_slow_for_its_cycle_is_refused_naming_it() -> None:
    table = _example_table()
    table["channels"]["drives"]["bitrate"] = 500_000
    with pytest.raises(CanConfigError, match=r"can.channels.drives: its cycle's 7.3 frames take"):
        check_cycle(load_can_config(table, EXAMPLE.parent))
