"""The console's status lines (console/status_view.py) from the server's status fields."""

from __future__ import annotations

from console.status_view import drivers_line

BUS = {"kind": "can", "health": "ok", "newest_sample_age_ms": "0.1"}
COUNTS = {"late_frames": "48", "short_cycles": "7", "bad_frames": "0"}


def test_the_drivers_line_shows_a_bus_and_its_counts() -> None:
    assert drivers_line(BUS | COUNTS) == (
        "**Drivers** can · ok · newest sample 0.1 ms old · 48 late frames in 7 cycles · "
        "0 bad frames"
    )


def test_the_simulated_rig_and_an_older_server_show_no_counts() -> None:
    simulated = dict(BUS, kind="simulated") | dict.fromkeys(COUNTS, "0")
    assert drivers_line(simulated) == "**Drivers** simulated · ok · newest sample 0.1 ms old"
    assert drivers_line(BUS) == "**Drivers** can · ok · newest sample 0.1 ms old"
    assert drivers_line({}) == "**Drivers** ? · ? · newest sample ? ms old"


def test_a_console_without_its_router_says_link_lost_not_server_gone() -> None:
    from console.status_view import status_view  # noqa: PLC0415

    gone = status_view(None, False, float("inf"), False)
    assert gone.warning.startswith("server not running")
    unlinked = status_view(None, False, float("inf"), False, linked=False)
    assert unlinked.warning.startswith("LINK LOST: this console has no link to the bus")
    stale = status_view(None, True, 0.8, False)
    assert stale.warning.startswith("LINK LOST: STALE DATA")
