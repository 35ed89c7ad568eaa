"""The current-step fits (identification/step_fit.py) on the simulated plant, and the cut.

The plant's motors are 20 % off the data sheet (tests/identification_sim.py); the fits
must find J/c and d/c within 5 % and M_C/c within 20 % of the true ratios, noise-free
and with the sensors' noise and quantisation.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest

from contract.messages import Event
from contract.states import EventKind
from identification.errors import IdentificationError
from identification.identify import Identification, identify_session
from identification.session_cut import find_experiments, parse_mark
from identification.step_fit import StepData, StepFit, fit_steps, simulate_step
from recordings.session_reader import read_session
from tests import identification_sim as sim


@pytest.fixture(scope="module", params=[False, True], ids=["clean", "noisy"])
def steps_identified(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Identification:
    path = tmp_path_factory.mktemp("steps") / "steps.mcap"
    sim.session_file(path, sim.ankle_steps, sim.bowden_steps, noisy=request.param)
    return identify_session(read_session(path))


def _errors(fit: StepFit | None, device: str) -> tuple[float, float, float]:
    assert fit is not None
    params = getattr(sim.true_params(), device)
    c = params.torque_constant_Nm_per_A
    truth = (params.motor_inertia_kg_m2, params.motor_viscous_Nm_s_per_rad, params.motor_coulomb_Nm)
    J, d, M = (fitted / (true / c) - 1.0 for fitted, true in zip(fit.theta, truth, strict=True))
    return J, d, M


@pytest.mark.parametrize("device", ["ankle", "bowden"])
def test_steps_recover_the_true_ratios(steps_identified: Identification, device: str) -> None:
    fit = getattr(steps_identified, device)
    J, d, M = _errors(fit, device)
    assert abs(J) < 0.05
    assert abs(d) < 0.05
    assert abs(M) < 0.20
    assert fit.nrmse < 0.01
    assert len(fit.steps) == 6
    # the standard errors are small next to the values, and the SI values are ratio x c
    assert all(0.0 < se < 0.05 * v for se, v in zip(fit.standard_errors, fit.theta, strict=True))
    assert fit.value(0)[0] == pytest.approx(fit.theta[0] * fit.torque_constant_Nm_per_A)


def test_ankle_steps_cut_at_the_range_limit_are_fitted_up_to_the_cut(
    steps_identified: Identification,
) -> None:
    fit = steps_identified.ankle
    assert fit is not None
    lengths = [len(step.current_A) for step in fit.steps]
    assert max(lengths) <= 500
    assert min(lengths) < 400  # the 1 A steps reach 0.35 rad well before 0.5 s
    for step in fit.steps:
        assert np.all(step.current_A == step.amplitude_A)  # no rest current in a window
        assert len(step.velocity_rad_s) == len(step.current_A) + 1


def test_simulate_step_is_the_step_response_of_eq_3() -> None:
    J, d, M = 1.2e-4, 3.0e-4, 0.1
    t = np.arange(301, dtype=np.float64) * 0.001
    step = StepData(1, 0.5, t, np.full(301, 20.0), np.full(300, 0.5), np.zeros(300))
    tau = J / d
    expected = 20.0 * np.exp(-t / tau) + (0.5 - M) / d * (1.0 - np.exp(-t / tau))
    np.testing.assert_allclose(simulate_step(step, (J, d, M), 0.001), expected, rtol=1e-9)


def _event(seq: int, detail: str, new: dict[str, float] | None = None) -> Event:
    return Event(seq=seq, kind=EventKind.EXPERIMENT, detail=detail, t_s=seq * 0.001, new=new)


def test_a_step_window_ends_at_the_next_event_or_its_duration() -> None:
    events = [
        _event(10, "begin ankle-steps: steps", {"amplitude": 1.0}),
        _event(20, "step ankle-steps 1 of 2: 1 A", {"step": 1, "steps": 2, "part": 1,
               "amplitude": 1.0, "duration_s": 0.5}),
        _event(120, "rest ankle-steps 1 of 2: back"),
        _event(900, "step ankle-steps 2 of 2: -1 A", {"step": 2, "steps": 2, "part": 1,
               "amplitude": -1.0, "duration_s": 0.05}),
        _event(1000, "rest ankle-steps 2 of 2: back"),
        _event(1500, "end ankle-steps: stopped by console"),
        Event(seq=1600, kind=EventKind.MARKER, detail="trial 2", t_s=1.6),
    ]  # fmt: skip
    (run,) = find_experiments(events, 0.001)
    assert [(w.start_seq, w.stop_seq, w.amplitude) for w in run.steps] == [
        (20, 120, 1.0),
        (900, 950, -1.0),
    ]
    assert not run.completed
    assert run.outcome == "stopped by console"


def test_the_detail_strings_are_read_in_one_place() -> None:
    mark = parse_mark("step cable-spring 4 of 6: triangle to 300 N")
    assert (mark.phase, mark.name, mark.index, mark.count) == ("step", "cable-spring", 4, 6)
    assert mark.text == "triangle to 300 N"
    end = parse_mark("end ankle-steps: aborted: cable force limit")
    assert (end.phase, end.index, end.text) == ("end", None, "aborted: cable force limit")
    with pytest.raises(IdentificationError, match="not understood"):
        parse_mark("started ankle-steps")


@pytest.mark.parametrize(
    ("events", "message"),
    [
        ([_event(1, "begin ankle-steps: x"), _event(5, "step ankle-steps 1 of 3: x")],
         "ankle-steps: begun at t 0.001 s but never ended"),
        ([_event(5, "step bowden-steps 1 of 3: x")], "bowden-steps: step at t 0.005 s without"),
        ([_event(1, "begin ankle-steps: x"), _event(2, "begin cable-spring: x")],
         "cable-spring: begins at t 0.002 s while ankle-steps has not ended"),
    ],
)  # fmt: skip
def test_experiments_cut_short_are_errors(events: list[Event], message: str) -> None:
    with pytest.raises(IdentificationError, match=message):
        find_experiments(events, 0.001)


def test_fewer_than_three_steps_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    sim.session_file(path, lambda run: sim.ankle_steps(run, (0.5, -0.5)))
    with pytest.raises(IdentificationError, match="ankle-steps: 2 steps recorded, at least 3"):
        identify_session(read_session(path))


def test_steps_with_the_cable_pulling_are_refused(tmp_path: Path) -> None:
    run = sim.Run(sim.true_params(), noisy=False)
    sim.bowden_steps(run)
    # step 1 runs from tick 200 to 700: the load cell says the cable pulls in it
    run.samples = [
        msgspec.structs.replace(s, bowden_force_N=80.0) if 300 <= s.seq < 700 else s
        for s in run.samples
    ]
    path = run.write(tmp_path / "attached.mcap")
    with pytest.raises(IdentificationError, match="bowden-steps: the cable pulls in step 1"):
        identify_session(read_session(path))


def test_a_fit_that_is_non_physical_is_an_error() -> None:
    # a motor whose velocity runs away (negative damping) is not one eq. (1) describes
    t = np.arange(301, dtype=np.float64) * 0.001
    steps = []
    for k, current in enumerate((0.5, -0.5, 1.0), start=1):
        step = StepData(k, current, t, np.zeros(301), np.full(300, current), np.zeros(300))
        velocity = simulate_step(step, (1.2e-4, -3.0e-4, 0.1), 0.001)
        steps.append(StepData(k, current, t, velocity, step.current_A, step.load_A))
    with pytest.raises(IdentificationError, match=r"ankle-steps: non-physical fit, d/c = -0\.0003"):
        fit_steps("ankle-steps", steps, 0.001, 0.0335, (1.2e-4, 3.0e-4, 0.1))
