"""The start-up bench's report: its section replaces its previous one and nothing else,
and its verdicts follow the numbers. No timings here: bench/startup.py measures them.
"""

from __future__ import annotations

from bench.background import Background
from bench.report_startup import HEADING, startup_lines
from bench.sections import replace_section
from bench.startup import ImportTime, Start, StartupResult, UpStart
from bench.stats import Spread


def _result(warm_s: float, page_s: float, other_cpu_s: float) -> StartupResult:
    hit = {"ankle": "hit", "bowden": "hit"}
    return StartupResult(
        cold=(Start(9.0, {"ankle": "miss", "bowden": "miss"}),),
        warm=(Start(warm_s, hit), Start(1.0, hit)),
        up=(UpStart(page_s, 1.5),),
        heavy_imports=(ImportTime("control", Spread.of([4.0])),),
        entry_imports=(ImportTime("server.loop_process", Spread.of([0.5])),),
        python_floor_s=Spread.of([0.02]),
        warm_heavy=(),
        load_before=(0.1, 0.2, 0.3),
        load_after=(0.1, 0.2, 0.3),
        background=Background(other_cpu_s=other_cpu_s, steal_s=0.0, realtime_others=()),
        elapsed_s=100.0,
    )


def test_the_section_replaces_only_its_own_text() -> None:
    section = [HEADING, "", "new"]
    before = "# Benchmarks\n\n## 5. Recorder\n\nr\n"
    appended = replace_section(before, section)
    assert appended == f"# Benchmarks\n\n## 5. Recorder\n\nr\n\n{HEADING}\n\nnew\n"
    assert replace_section(appended, [HEADING, "", "newer"]).endswith(f"{HEADING}\n\nnewer\n")
    middle = f"# B\n\n{HEADING}\n\nold\nold\n\n## 7. Later\n\nl\n"
    assert replace_section(middle, section) == f"# B\n\n{HEADING}\n\nnew\n\n## 7. Later\n\nl\n"


def test_verdicts_follow_the_slowest_run_and_the_load() -> None:
    met = "\n".join(startup_lines(_result(warm_s=2.9, page_s=4.9, other_cpu_s=0.5)))
    assert met.count("**met**") == 2
    assert "The machine was quiet" in met
    missed = "\n".join(startup_lines(_result(warm_s=3.1, page_s=5.1, other_cpu_s=50.0)))
    assert missed.count("**not met**") == 2
    assert "**The machine was not quiet**" in missed
    assert "| ankle hit, bowden hit |" in missed
