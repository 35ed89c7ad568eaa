"""Everything an identification writes: the device file, the figures and the text report.

Beside the device file (by default `<stem>.device-params.toml` next to the recording):
`<stem>.ankle-steps.png`, `<stem>.bowden-steps.png`, `<stem>.cable-spring.png` for the
experiments fitted, and `<stem>.identification.txt`, `<stem>` being the recording's.
Dataflow position: the end of `biartic identify`.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from identification.device_file import write_device_file
from identification.identify import Identification, device_tables
from identification.report_text import report_lines
from identification.session_cut import ANKLE_STEPS, BOWDEN_STEPS, CABLE_SPRING

DEVICE_FILE_SUFFIX = ".device-params.toml"


def default_device_file(recording: Path) -> Path:
    return recording.with_name(recording.stem + DEVICE_FILE_SUFFIX)


def write_outputs(
    ident: Identification, recording: Path, device_file: Path, identified_at: datetime
) -> list[Path]:
    """Write every output; the paths written, the device file first."""
    # matplotlib takes a second to import: only when there is something to draw
    from identification.figures import write_spring_figure, write_step_figure  # noqa: PLC0415

    tables = device_tables(ident)
    written = [write_device_file(device_file, recording, identified_at, ident.experiments, tables)]
    folder, stem = device_file.parent, recording.stem
    if ident.ankle is not None:
        path = folder / f"{stem}.{ANKLE_STEPS}.png"
        written.append(write_step_figure(ident.ankle, path, "ankle prosthesis motor"))
    if ident.bowden is not None:
        path = folder / f"{stem}.{BOWDEN_STEPS}.png"
        written.append(write_step_figure(ident.bowden, path, "Bowden actuator motor"))
    if ident.cable is not None:
        written.append(write_spring_figure(ident.cable, folder / f"{stem}.{CABLE_SPRING}.png"))
    report = folder / f"{stem}.identification.txt"
    report.write_text("\n".join(report_lines(ident, recording, tables)), encoding="utf-8")
    written.append(report)
    return written
