"""BENCHMARKS.md's sections: each bench replaces its own and leaves the others.

Dataflow position: the last step of every `python -m bench.*` that writes a section.
"""

from __future__ import annotations

import sys
from pathlib import Path


def replace_section(text: str, section: list[str]) -> str:
    """BENCHMARKS.md with `section` (its first line is its heading) in place of its
    previous one, or appended."""
    heading = section[0]
    lines = text.rstrip("\n").split("\n")
    start = next((i for i, line in enumerate(lines) if line == heading), None)
    if start is None:
        return "\n".join([*lines, "", *section]) + "\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    after = lines[end:]
    return "\n".join([*lines[:start], *section, *([""] if after else []), *after]) + "\n"


def write_section(path: Path, section: list[str]) -> None:
    """Print `section` and put it into the file at `path` in place of its previous one."""
    print("\n".join(section))
    path.write_text(replace_section(path.read_text(encoding="utf-8"), section), encoding="utf-8")
    print(f"bench: wrote {section[0].removeprefix('## ')} of {path.name}", file=sys.stderr)
