"""A finished experiment fitted in the console: its values, their errors and its figure.

`fit_run` is identification's `biartic identify` on the samples and events the console
kept (console/experiment_capture.py), as an in-memory `Session`, against the nominal
data sheets (the fits give ratios to the torque constants, which come from them):
`summary_lines`, then every fitted value of the device tables with its standard error
and nrmse, and the experiment's figure as a PNG in the console's temporary folder. A
fit that fails says its IdentificationError. `Fitter` runs it in a thread of its own:
a fit takes up to seconds, and the matplotlib import one more, which no viser
callback and no refresh frame may wait for.
Dataflow position: the console, between the capture and the identify panel.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from console.experiment_capture import ExperimentRun
from identification.device_file import FITTED
from identification.errors import IdentificationError
from identification.identify import Identification, device_tables, identify_session
from identification.report_text import summary_lines
from recordings.session_reader import Session


@dataclass(frozen=True, slots=True)
class FitResult:
    name: str
    lines: tuple[str, ...]
    """The summary, then each fitted value; empty when the fit failed."""
    error: str = ""
    """Why there is no fit (the IdentificationError's message), or empty."""
    figure: Path | None = None
    """The PNG written."""
    image: npt.NDArray[np.uint8] | None = None
    """The same figure as RGBA pixels, for viser's image."""


def value_lines(ident: Identification) -> list[str]:
    """`[bowden] motor_inertia_kg_m2 = 1.23e-05 +/- 2.1e-08 (nrmse 0.53%)`, fitted only."""
    lines = []
    for table, entries in device_tables(ident).items():
        for key, entry in entries.entries.items():
            if entry.source != FITTED:
                continue
            error = "" if entry.standard_error is None else f" +/- {entry.standard_error:.2g}"
            quality = "" if entry.nrmse is None else f" (nrmse {entry.nrmse:.2%})"
            lines.append(f"[{table}] {key} = {entry.value:.6g}{error}{quality}")
    return lines


def fit_run(run: ExperimentRun, folder: Path, serial: int = 0) -> FitResult:
    """Identify one finished experiment; the figure goes to `folder`."""
    if not run.seen_begin:
        return FitResult(run.name, (), "the console came while it ran: no recording to fit")
    session = Session(
        path=Path(f"{run.name} (live)"), samples=list(run.samples), events=list(run.events)
    )
    try:
        ident = identify_session(session)
    except IdentificationError as error:
        return FitResult(run.name, (), str(error))
    notes = []
    if run.truncated:
        notes.append("note: longer than the console keeps; fitted from its start")
    if run.missing:
        notes.append(f"note: {run.missing} ticks of telemetry did not reach the console")
    lines = (*summary_lines(ident), *value_lines(ident), *notes)
    try:
        figure = _figure(ident, folder / f"{serial:03d}-{run.name}.png")
        image = None if figure is None else _pixels(figure)
    except (OSError, ValueError) as error:  # a figure that cannot be drawn keeps the values
        return FitResult(run.name, (*lines, f"no figure: {error}"))
    return FitResult(run.name, lines, "", figure, image)


def _figure(ident: Identification, path: Path) -> Path | None:
    # matplotlib takes a second to import: only in the fitter's thread, when there is a fit
    from identification.figures import write_spring_figure, write_step_figure  # noqa: PLC0415

    if ident.ankle is not None:
        return write_step_figure(ident.ankle, path, "ankle prosthesis motor")
    if ident.bowden is not None:
        return write_step_figure(ident.bowden, path, "Bowden actuator motor")
    if ident.cable is not None:
        return write_spring_figure(ident.cable, path)
    return None


def _pixels(path: Path) -> npt.NDArray[np.uint8]:
    """A PNG as 8-bit RGBA (matplotlib reads PNG as floats in [0, 1])."""
    from matplotlib.image import imread  # noqa: PLC0415

    pixels = np.asarray(imread(path))
    if pixels.dtype != np.uint8:
        pixels = (np.clip(pixels, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return pixels


class Fitter:
    """One worker thread that fits the runs it is given, the newest last."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._queued: ExperimentRun | None = None
        self._serial = 0
        self.fitting = ""
        """The experiment being fitted now; empty when none."""
        self.result: FitResult | None = None
        """The newest fit's result; None before the first, or since a new experiment began."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="fitter")
        self._thread.start()

    def submit(self, run: ExperimentRun) -> None:
        with self._lock:
            self._queued = run
            self.fitting = run.name
            self.result = None
        self._wake.set()

    def forget(self) -> None:
        """A new experiment, or another rig: the last result is not the page's any more."""
        with self._lock:
            self._queued = None
            self.result = None
            self._serial += 1  # a fit under way now is dropped when it ends

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            with self._lock:
                run, self._queued = self._queued, None
                self._wake.clear()
                self._serial += 1
                serial = self._serial
            if run is None:
                continue
            try:
                result = fit_run(run, self.folder, serial)
            except Exception as error:  # a bug in a fit must not end the worker
                result = FitResult(run.name, (), f"the fit failed: {type(error).__name__}: {error}")
            with self._lock:
                if serial == self._serial:
                    self.result = result
                if self._queued is None:
                    self.fitting = ""

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(5.0)
