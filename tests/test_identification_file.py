"""The device-parameter file and `biartic identify`: what is written, and every refusal."""

from __future__ import annotations

import math
import tomllib
from datetime import UTC, datetime
from pathlib import Path

import pytest

from biartic.cli import main
from identification.device_file import DATA_SHEET, Entry, Table, format_device_file, toml_string
from recordings.session_reader import read_session
from tests import identification_sim as sim
from tests.session_files import write_session

STAMP = datetime(2026, 12, 18, 12, 0, 0, tzinfo=UTC)


@pytest.fixture(scope="module")
def all_three(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("identify") / "session.mcap"
    return sim.session_file(path, sim.ankle_steps, sim.bowden_steps, sim.cable_spring, noisy=True)


def test_identify_writes_the_device_file_figures_and_report(
    all_three: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["identify", str(all_three)]) == 0
    out = capsys.readouterr().out
    folder = all_three.parent
    device_file = folder / "session.device-params.toml"
    names = [
        "session.device-params.toml", "session.ankle-steps.png", "session.bowden-steps.png",
        "session.cable-spring.png", "session.identification.txt",
    ]  # fmt: skip
    for name in names:
        assert (folder / name).stat().st_size > 0
        assert str(folder / name) in out
    assert "ankle-steps: 6 steps" in out
    doc = tomllib.loads(device_file.read_text())
    assert doc["identification"]["recording"] == "session.mcap"
    assert doc["identification"]["experiments"] == ["ankle-steps", "bowden-steps", "cable-spring"]
    assert set(doc) == {"identification", "ankle", "bowden"}
    inertia = doc["ankle"]["motor_inertia_kg_m2"]
    assert set(inertia) == {"value", "standard_error", "source", "experiment", "nrmse"}
    assert (inertia["source"], inertia["experiment"]) == ("fitted", "ankle-steps")
    true = sim.true_params()
    assert inertia["value"] == pytest.approx(true.ankle.motor_inertia_kg_m2, rel=0.05)
    assert doc["ankle"]["torque_constant_Nm_per_A"] == {"value": 0.0335, "source": DATA_SHEET}
    bowden = doc["bowden"]
    assert bowden["stiffness_linear_N_per_m"]["experiment"] == "cable-spring"
    assert bowden["stiffness_quadratic_N_per_m2"]["value"] == pytest.approx(
        true.bowden.stiffness_quadratic_N_per_m2, rel=0.05
    )
    # J_B in SI units is the fitted ratio times the data sheet's c_B, not the true c_B
    c_ratio = true.bowden.torque_constant_Nm_per_A / bowden["torque_constant_Nm_per_A"]["value"]
    assert bowden["motor_inertia_kg_m2"]["value"] * c_ratio == pytest.approx(
        true.bowden.motor_inertia_kg_m2, rel=0.05
    )
    report = (folder / "session.identification.txt").read_text()
    assert "hysteresis" in report
    assert "J/c" in report
    assert "paper takes it from the data sheet" in report


def test_only_the_tables_of_the_experiments_fitted_are_written(tmp_path: Path) -> None:
    recording = sim.session_file(tmp_path / "ankle.mcap", sim.ankle_steps)
    out = tmp_path / "elsewhere" / "lab.toml"
    out.parent.mkdir()
    assert main(["identify", str(recording), "--out", str(out)]) == 0
    doc = tomllib.loads(out.read_text())
    assert set(doc) == {"identification", "ankle"}
    assert doc["identification"]["experiments"] == ["ankle-steps"]
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "ankle.ankle-steps.png", "ankle.identification.txt", "lab.toml",
    ]  # fmt: skip


def test_floats_read_back_exactly_and_strings_are_escaped() -> None:
    values = [4.1e-06, 1.0 / 3.0, 800.0, 123456789.123456789, 5e-324]
    tables = {
        "ankle": Table({f"v{i}": Entry(v, "fitted", v / 7, "ankle-steps", 0.01) for i, v in
                        enumerate(values)}, ["a comment"]),
    }  # fmt: skip
    name = Path('we"ird\\name\n.mcap')
    text = format_device_file(name, STAMP, ["ankle-steps"], tables)
    doc = tomllib.loads(text)
    assert doc["identification"] == {
        "recording": name.name, "identified_at": "2026-12-18T12:00:00Z",
        "experiments": ["ankle-steps"],
    }  # fmt: skip
    for i, v in enumerate(values):
        assert doc["ankle"][f"v{i}"]["value"] == v
        assert doc["ankle"][f"v{i}"]["standard_error"] == v / 7
    awkward = "tab\there \x7f"
    assert tomllib.loads("x = " + toml_string(awkward))["x"] == awkward
    with pytest.raises(ValueError, match="cannot be a device parameter"):
        format_device_file(name, STAMP, [], {"ankle": Table({"x": Entry(math.nan, "fitted")})})


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1
    return lines[0]


def test_a_recording_without_experiments_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_session(tmp_path / "walk.mcap")
    assert main(["identify", str(path)]) == 1
    assert _one_line_error(capsys).endswith("walk.mcap: no experiment in the recording")
    assert not (tmp_path / "walk.device-params.toml").exists()


def test_an_experiment_cut_short_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = sim.Run(sim.true_params(), noisy=False)
    sim.ankle_steps(run)
    run.events = run.events[:-1]  # the recording stops before the experiment's end
    path = run.write(tmp_path / "cut.mcap")
    assert main(["identify", str(path)]) == 1
    line = _one_line_error(capsys)
    assert line.startswith("biartic identify: error: ankle-steps: begun at t 0.200 s")
    assert "never ended" in line


def test_too_few_steps_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = sim.session_file(tmp_path / "few.mcap", lambda run: sim.bowden_steps(run, (1.0,)))
    assert main(["identify", str(path)]) == 1
    assert "bowden-steps: 1 steps recorded, at least 3 are needed" in _one_line_error(capsys)


def test_a_stopped_experiment_is_fitted_from_its_steps_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = sim.Run(sim.true_params(), noisy=False)
    sim.bowden_steps(run)
    end = run.events[-1]
    run.events[-1] = type(end)(
        seq=end.seq, kind=end.kind, detail="end bowden-steps: stopped by console", t_s=end.t_s
    )
    path = run.write(tmp_path / "stopped.mcap")
    assert main(["identify", str(path)]) == 0
    assert "note: bowden-steps: ended 'stopped by console'" in capsys.readouterr().out
    assert read_session(path).complete


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["identify", "/nonexistent/x.mcap"], "No such file or directory"),
        (["identify"], "give either FILE or --experiment NAME|all"),
        (["identify", "x.mcap", "--experiment", "all"], "give either FILE or --experiment"),
        (["identify", "--experiment", "ankle-jumps"], "--experiment must be one of all, ankle"),
        (["identify", "--experiment", "all", "--rig", "no/slash"], "rig"),
    ],
)
def test_argument_and_file_errors_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    assert message in _one_line_error(capsys)
