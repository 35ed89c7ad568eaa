"""`biartic server --sim` starts from its design cache: designs once, then loads them.

Three starts on one cache directory, each seen through the server's design reply: the
first designs both controllers and stores them, the second finds both, and after one
file is damaged the third designs that one again and rewrites it. How long a start takes
is measured in bench/startup.py, not here.
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.bus_helpers import running_server


def _cache_report(directory: Path) -> dict[str, object]:
    """The `cache` part of the design reply of a server started on `directory`."""
    with running_server("startup", "--no-realtime", "--design-cache", str(directory)) as client:
        ok, design = client.get(client.keys.design)
    assert ok
    assert isinstance(design, dict)
    report = design["cache"]
    assert isinstance(report, dict)
    return report


def _file_of(directory: Path, name: str) -> Path:
    (path,) = (
        p
        for p in directory.glob("*.json")
        if json.loads(p.read_text())["inputs"]["model"]["name"] == name
    )
    return path


def test_the_second_start_designs_nothing_and_a_damaged_file_is_replaced(
    tmp_path: Path,
) -> None:
    directory = tmp_path / "designs"
    cold = _cache_report(directory)
    assert cold == {"directory": str(directory), "ankle": "miss", "bowden": "miss"}
    assert len(list(directory.glob("*.json"))) == 2
    warm = _cache_report(directory)
    assert warm == {"directory": str(directory), "ankle": "hit", "bowden": "hit"}

    damaged = _file_of(directory, "bowden")
    damaged.write_text('{"inputs": ', encoding="utf-8")
    repaired = _cache_report(directory)
    assert repaired == {"directory": str(directory), "ankle": "hit", "bowden": "replaced"}
    assert json.loads(damaged.read_text())["design"]["model"]["name"] == "bowden"
    assert len(list(directory.glob("*.json"))) == 2
    assert not list(directory.glob(".*.tmp"))
