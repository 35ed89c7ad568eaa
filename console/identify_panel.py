"""One operator browser's "Identify" folder: run an identification experiment, watch it,
see its fit.

The experiments are the rig's (`RigDescription.experiments`): a dropdown of them, the
amplitude (the server's default; the page does not clamp it, the server refuses beyond
its maximum and the refusal shows verbatim), and what the chosen one will do. "Run
experiment" asks first ("Run bowden-steps at 0.6 A? The rig will move: ..."); only
"Yes, run" sends the `experiment` command. While it runs the folder shows its latest
event, the pose the operator is asked to take with "Confirm pose" (hardware only: a
simulated wearer takes its poses itself) and "Stop experiment"; E-STOP stays where it
is. When it ends, `ExperimentWatch` (one per console) hands a completed run to the
fitter's thread and every operator's folder shows the fitted values and the figure, or
why there is none. A rig that lists no experiments (a replay, an older server) gets a
note instead of the controls; a rig of another type than the bypass rig (the test
robot) does not get the folder at all.
Dataflow position: the console, between a browser and the rig client.
"""

from __future__ import annotations

import html
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import viser

from console.experiment_capture import ExperimentCapture, pose_request, progress_line
from console.experiment_fit import Fitter
from console.rig_client import RigClient
from console.status_view import error_markdown
from contract.experiments import POSE_INSTRUCTIONS, ExperimentInfo
from contract.messages import Status

NO_EXPERIMENTS = "*This rig lists no identification experiments (a replay, or an older server).*"
_BLANK = np.zeros((1, 1, 4), dtype=np.uint8)


@dataclass(frozen=True, slots=True)
class IdentifyView:
    """What every operator's folder shows of the experiments, from the refresh loop."""

    progress: str = ""
    pose: str = ""
    """The pose the running experiment waits for (hardware); empty if none."""
    running: bool = False
    result: str = ""
    """Markdown: the fit's values, why there is none, or that it is under way."""
    figure: npt.NDArray[np.uint8] | None = None
    """The fit's figure as RGBA pixels; None without one."""


def about_markdown(info: ExperimentInfo) -> str:
    """What an experiment will do, what it fits, its poses and how long it takes."""
    poses = ", ".join(str(pose) for pose in info.poses)
    return (
        f"**{info.title}.** {info.summary}  \n**Fits** {info.fits}  \n**Poses** {poses}  \n"
        f"**About** {info.duration_s:g} s on a simulated rig; default {info.amplitude_default:g}"
        f" {info.amplitude_unit}, at most {info.amplitude_max:g} {info.amplitude_unit}"
    )


def question_markdown(info: ExperimentInfo, amplitude: float) -> str:
    """The confirmation asked before an experiment is sent."""
    poses = "; ".join(f"{pose} ({POSE_INSTRUCTIONS[pose]})" for pose in info.poses)
    return (
        f"**Run {info.name} at {amplitude:g} {info.amplitude_unit}? The rig will move: "
        f"poses {poses}.**"
    )


def result_markdown(name: str, lines: tuple[str, ...], error: str) -> str:
    if error:
        return error_markdown(f"{name}: no fit: {error}")
    body = "  \n".join(html.escape(line, quote=False) for line in lines)
    return f"**Fit of {name}**  \n{body}"


class ExperimentWatch:
    """The console's one view of the experiments: progress, and the fit of each run."""

    def __init__(self, capture: ExperimentCapture, folder: Path) -> None:
        self.capture = capture
        self.folder = folder
        self.fitter = Fitter(folder)
        self._serial = capture.serial
        self._note = ""
        """Why a run that ended has no fit (stopped, aborted, joined late); empty if none."""

    def update(self, status: Status | None) -> IdentifyView:
        """In the refresh loop: hand a finished run to the fitter, say where things stand."""
        if self.capture.serial != self._serial:  # a new experiment began, or another rig
            self._serial = self.capture.serial
            self.fitter.forget()
            self._note = ""
        run = self.capture.take_finished()
        if run is not None:
            if run.done:
                self.fitter.submit(run)
            else:
                self._note = f"**{run.name} {run.outcome}**: no fit"
        running = status is not None and status.state == "experiment"
        detail = self.capture.latest_detail
        if running and not detail and status is not None:  # came while it ran: status says
            detail = status.experiment
        result = self.fitter.result
        if result is not None:
            shown = result_markdown(result.name, result.lines, result.error)
        elif self.fitter.fitting:
            shown = f"*fitting {self.fitter.fitting}…*"
        else:
            shown = self._note
        return IdentifyView(
            progress=progress_line(detail) if detail else "",
            pose=pose_request(detail) if running else "",
            running=running,
            result=shown,
            figure=None if result is None else result.image,
        )

    def close(self) -> None:
        self.fitter.close()
        shutil.rmtree(self.folder, ignore_errors=True)


class IdentifyPanel:
    def __init__(
        self,
        client: viser.ClientHandle,
        rig: RigClient,
        is_operator: Callable[[int | None], bool],
    ) -> None:
        self.client = client
        self.rig = rig
        self._is_operator = is_operator
        self.experiments: dict[str, ExperimentInfo] = {}
        self._chosen = ""
        self._pending: tuple[str, float] | None = None
        """The experiment and amplitude asked about, until "Yes, run" or "Cancel"."""
        self._figure: npt.NDArray[np.uint8] | None = None
        gui = client.gui
        self._folder = gui.add_folder("Identify", order=12)
        with self._folder:
            self.none_note = gui.add_markdown(NO_EXPERIMENTS, order=0)
            self.choice = gui.add_dropdown("Experiment", ("none",), visible=False, order=1)
            self.amplitude = gui.add_number(
                "Amplitude [A]", initial_value=0.0, step=0.01, visible=False, order=2
            )
            self.about = gui.add_markdown("", order=3)
            self.run = gui.add_button("Run experiment", visible=False, order=4)
            self.question = gui.add_markdown("", visible=False, order=5)
            self.yes = gui.add_button("Yes, run", color="orange", visible=False, order=6)
            self.cancel = gui.add_button("Cancel", visible=False, order=7)
            self.error = gui.add_markdown("", order=8)
            self.progress = gui.add_markdown("", order=9)
            self.pose = gui.add_markdown("", visible=False, order=10)
            self.confirm = gui.add_button("Confirm pose", color="green", visible=False, order=11)
            self.stop = gui.add_button("Stop experiment", visible=False, order=12)
            self.result = gui.add_markdown("", order=13)
            self.figure = gui.add_image(_BLANK, format="png", visible=False, order=14)
        self.run.on_click(self._on_run)
        self.yes.on_click(self._on_yes)
        self.cancel.on_click(self._on_cancel)
        self.confirm.on_click(self._on_confirm)
        self.stop.on_click(self._on_stop)

    # the operator's clicks --------------------------------------------------------------

    def _on_run(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        info = self.experiments.get(self.choice.value)
        if not self._is_operator(event.client_id) or info is None:
            return
        amplitude = float(self.amplitude.value)
        self._pending = (info.name, amplitude)
        self.question.content = question_markdown(info, amplitude)
        self._asking(True)

    def _on_yes(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        pending, self._pending = self._pending, None
        self._asking(False)
        if not self._is_operator(event.client_id) or pending is None:
            return
        name, amplitude = pending
        self._send("experiment", name=name, amplitude=amplitude)

    def _on_cancel(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        self._pending = None
        self._asking(False)

    def _on_confirm(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if self._is_operator(event.client_id):
            self._send("confirm")

    def _on_stop(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if self._is_operator(event.client_id):
            self._send("stop")

    def _send(self, command: str, **fields: object) -> None:
        reply = self.rig.command(command, **fields)
        if reply is None:
            self._show_error(self.rig.no_answer())
        else:
            self._show_error("" if reply.ok else reply.error)

    def _asking(self, asking: bool) -> None:
        self.question.visible = asking
        self.yes.visible = asking
        self.cancel.visible = asking
        self.run.visible = not asking and bool(self.experiments)

    def forget_pending(self) -> None:
        """After a rig switch: a question about the old rig's experiment is void."""
        self._pending = None
        self._asking(False)

    def _show_error(self, text: str) -> None:
        shown = error_markdown(text)
        if self.error.content != shown:
            self.error.content = shown

    # following the rig, in the refresh loop's thread ------------------------------------

    def show_folder(self, shown: bool) -> None:
        """The folder is the bypass rig's: hidden for a rig of another type."""
        if self._folder.visible != shown:
            self._folder.visible = shown

    def show(self, view: IdentifyView, experiments: list[ExperimentInfo]) -> None:
        self._show_experiments(experiments)
        self.run.disabled = view.running
        if view.running and self._pending is not None:
            self.forget_pending()
        self._set(self.progress, f"**{view.progress}**" if view.progress else "")
        self._set(self.pose, f"### Take the pose\n**{view.pose}**" if view.pose else "")
        self.pose.visible = self.confirm.visible = bool(view.pose)
        self.stop.visible = view.running
        self._set(self.result, view.result)
        if view.figure is not self._figure:
            self._figure = view.figure
            if view.figure is not None:
                self.figure.image = view.figure
            self.figure.visible = view.figure is not None

    def _show_experiments(self, experiments: list[ExperimentInfo]) -> None:
        offered = {str(info.name): info for info in experiments}
        if list(offered) != list(self.experiments):
            self.experiments = offered
            if offered:
                self.choice.options = tuple(offered)
            self._chosen = ""
            self.none_note.visible = not offered
            for handle in (self.choice, self.amplitude, self.about):
                handle.visible = bool(offered)
            self._asking(False)
        info = offered.get(self.choice.value)
        if info is not None and info.name != self._chosen:
            self._chosen = info.name
            self.amplitude.label = f"Amplitude [{info.amplitude_unit}]"
            self.amplitude.value = info.amplitude_default  # type: ignore[misc]  # (viser's setter)
            self.about.content = about_markdown(info)

    @staticmethod
    def _set(handle: viser.GuiMarkdownHandle, content: str) -> None:
        if handle.content != content:
            handle.content = content
