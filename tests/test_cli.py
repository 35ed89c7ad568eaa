"""The `biartic` command line, in process through main() and once as `python -m biartic`."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from biartic.cli import main
from biartic.commands.simulate import Progress
from drivers.backends import SimSettings
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.backend import SimulatedBackend
from recordings.format import SESSION_METADATA
from recordings.session_reader import read_session
from server.normative import ankle_reference, normative_curves
from server.simulate import SimulationConfig, SimulationConfigError

SIMULATE_KEYS = (
    "strides",
    "stride_time_s",
    "ankle_torque_peak_Nm",
    "ankle_torque_rmse_Nm",
    "prosthesis_torque_rmse_Nm",
    "bowden_force_peak_N",
    "bowden_force_rmse_N",
    "swing_knee_torque_max_Nm",
    "swing_knee_torque_rms_Nm",
    "detected_touchdowns",
    "swing_knee_torque_true_stance_max_Nm",
    "swing_knee_torque_true_stance_rms_Nm",
    "true_strides",
    "touchdown_offset_vs_true_ms_mean",
    "touchdown_offset_vs_true_ms_sd",
    "missed_touchdowns_vs_true",
    "extra_touchdowns_vs_true",
    "realtime_factor",
    "config",
    "per_stride",
    "phase_bins",
    "device_params",
)

DESIGN_KEYS = (
    "feedforward_gain",
    "prefilter",
    "feedback_gain",
    "proportional_gain",
    "integral_gain",
    "feedforward_weights",
    "feedback_weights",
    "feedforward_poles_Hz",
    "feedback_poles_Hz",
    "feedforward_bandwidth_Hz",
    "feedback_bandwidth_Hz",
)


def test_design_json_has_both_actuators_at_the_target_bandwidths(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["design", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"ankle", "bowden"}
    for design in out.values():
        assert set(DESIGN_KEYS) <= set(design)
        assert design["feedforward_bandwidth_Hz"] == pytest.approx(8.0, rel=0.02)
        assert design["feedback_bandwidth_Hz"] == pytest.approx(2.5, rel=0.02)


def test_design_table_names_both_actuators(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["ankle", "bowden"]
    assert "feedforward bandwidth (Hz)" in out


def test_simulate_json_is_one_object_with_every_key(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--duration", "12", "--kappa", "0.4", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # stdout holds the JSON object and nothing else
    for key in SIMULATE_KEYS:
        assert key in out, key
    assert out["config"]["kappa"] == 0.4
    assert out["config"]["device_params_file"] is None
    assert out["device_params"] == {"file": None, "overridden": {}, "identification": {}}
    assert out["config"]["duration_s"] == 12.0
    assert out["strides"] >= 1
    assert out["strides"] == len(out["per_stride"])
    assert len(out["phase_bins"]) == 10
    assert "simulating: 100 %" in captured.err  # progress on stderr, a line per step
    assert "simulating" not in captured.out


def test_simulate_json_gives_the_plant_truth_the_servers_simulator_has_too(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`plant_truth`: the perturbed plant, the same for the same mismatch and seed in
    `biartic simulate` and in a server's simulated backend (RIG.toml `[sim]`)."""
    assert main(["simulate", "--duration", "1", "--mismatch", "0.2", "--seed", "7", "--json"]) == 0
    truth = json.loads(capsys.readouterr().out)["plant_truth"]
    ankle, bowden = AnkleProsthesisParams(), BowdenActuatorParams()
    assert set(truth) == {"ankle", "bowden"}
    assert set(truth["ankle"]) == {f.name for f in dataclasses.fields(ankle)}
    assert set(truth["bowden"]) == {f.name for f in dataclasses.fields(bowden)}
    for table, nominal in (("ankle", ankle), ("bowden", bowden)):
        for name in ("motor_inertia_kg_m2", "motor_viscous_Nm_s_per_rad", "motor_coulomb_Nm",
                     "torque_constant_Nm_per_A"):  # fmt: skip
            ratio = truth[table][name] / getattr(nominal, name)
            assert 0.8 <= ratio <= 1.2, (table, name, ratio)
            assert ratio != 1.0, (table, name)  # perturbed
    assert truth["ankle"]["gear_ratio_rad_per_rad"] == ankle.gear_ratio_rad_per_rad  # CAD: exact
    with SimulatedBackend(SimSettings(seed=7, mismatch=0.2), normative_curves(1.0)) as backend:
        assert backend.plant_truth() == truth


def test_simulate_report_has_strides_summary_and_phase_table(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["simulate", "--duration", "6", "--controller", "pid"]) == 0
    out = capsys.readouterr().out
    assert "pid" in out.splitlines()[0]
    for heading in ("per stride:", "summary:", "wearer's truth", "errors by gait phase:"):
        assert heading in out
    assert "prosthesis torque RMSE (M_P - M_P,des)" in out
    assert "realtime factor" in out


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--kappa", "nan"], "--kappa"),
        (["--kappa", "1.5"], "--kappa"),
        (["--speed", "inf"], "--speed"),
        (["--mass", "20"], "--mass"),
        (["--duration", "-1"], "--duration"),
        (["--mismatch", "0.6"], "--mismatch"),
        (["--controller", "foo"], "--controller"),
        (["--stiffness", "ten"], "--stiffness"),
    ],
)
def test_bad_arguments_exit_2_naming_the_argument(
    args: list[str], option: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1  # one line
    assert f"argument {option}:" in captured.err


def test_missing_reference_csv_exits_2_naming_the_argument(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nonexistent.csv"
    assert main(["simulate", "--reference-csv", str(missing), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1
    assert "argument --reference-csv:" in captured.err
    assert str(missing) in captured.err


def test_simulate_walks_with_a_reference_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    curves = ankle_reference(1.0, samples=100)
    path = tmp_path / "reference.csv"
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["gait_phase", "ankle_angle_rad", "ankle_moment_Nm_per_kg"])
        for k, (angle, moment) in enumerate(
            zip(curves.ankle_angle_rad, curves.ankle_moment_Nm_per_kg, strict=True)
        ):
            writer.writerow([k / 100, angle, moment])
    assert main(["simulate", "--duration", "2", "--reference-csv", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference_source"] == str(path)
    assert out["config"]["reference_csv"] == str(path)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_writes_a_line_per_tenth_unless_on_a_terminal() -> None:
    stream = io.StringIO()
    progress = Progress(stream, 60.0)
    for second in range(60):
        progress(second / 60)
    progress(1.0)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == [str(p) for p in range(0, 101, 10)]

    terminal = _Terminal()
    progress = Progress(terminal, 60.0)
    for second in range(60):
        progress(second / 60)
    progress(1.0)
    progress.close()
    text = terminal.getvalue()
    assert text.count("\r") == 61
    assert text.endswith("100 % (60 of 60 s)\n")


def test_no_command_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("kappa", math.nan),
        ("duration_s", 0.5),
        ("duration_s", 4000.0),
        ("speed_m_s", 2.5),
        ("stiffness_Nm_per_rad_kg", -1.0),
        ("mass_kg", math.inf),
        ("loading_factor", 2.0),
        ("seed", -1),
    ],
)
def test_simulation_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(SimulationConfigError, match=field) as error:
        SimulationConfig(**{field: value})  # type: ignore[arg-type]
    assert error.value.field == field


def test_python_m_biartic_runs_the_entry_point() -> None:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "biartic", "simulate", "--duration", "5", "--json"]
    done = subprocess.run(
        command, check=False, capture_output=True, text=True, timeout=120, env=env
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    for key in SIMULATE_KEYS:
        assert key in out, key


IDENTIFIED_TORQUE_CONSTANT_Nm_per_A = 0.0402
"""A device-parameter file's ankle torque constant, 20 % above the nominal 0.0335."""


def _device_params(tmp_path: Path, torque_constant_Nm_per_A: float) -> Path:
    path = tmp_path / "device-params.toml"
    path.write_text(
        "[identification]\nrecording = 'session.mcap'\n[ankle]\ntorque_constant_Nm_per_A = "
        f"{{ value = {torque_constant_Nm_per_A!r}, source = 'data sheet' }}\n",
        encoding="utf-8",
    )
    return path


def test_design_with_device_params_names_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A file that restates a nominal value designs what the nominal parameters do (a new
    value is a new LQR design, minutes on a busy machine: the PID run below shows that
    the values reach the controllers)."""
    nominal = AnkleProsthesisParams().torque_constant_Nm_per_A
    path = _device_params(tmp_path, nominal)
    assert main(["design", "--json"]) == 0
    without = json.loads(capsys.readouterr().out)
    assert main(["design", "--json", "--device-params", str(path)]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) == without
    assert f"designed from {path.resolve()}: ankle.torque_constant_Nm_per_A" in captured.err


def test_simulate_with_device_params_designs_from_the_file_and_keeps_the_plant(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The file changes what the controllers believe, never the simulated plant: the PID
    feedforward is 1 / (c_P / q_P) of the file's torque constant c_P."""
    path = _device_params(tmp_path, IDENTIFIED_TORQUE_CONSTANT_Nm_per_A)
    record = tmp_path / "walk.mcap"
    argv = ["--duration", "1", "--controller", "pid", "--device-params", str(path), "--json"]
    assert main(["simulate", *argv, "--record", str(record)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["device_params_file"] == str(path.resolve())
    assert out["device_params"] == {
        "file": str(path.resolve()),
        "overridden": {"ankle.torque_constant_Nm_per_A": IDENTIFIED_TORQUE_CONSTANT_Nm_per_A},
        "identification": {"recording": "session.mcap"},
    }
    nominal = AnkleProsthesisParams()
    ratio = IDENTIFIED_TORQUE_CONSTANT_Nm_per_A / nominal.torque_constant_Nm_per_A
    feedforward = out["designs"]["ankle"]["feedforward_A_per_unit"]
    nominal_feedforward = nominal.gear_ratio_rad_per_rad / nominal.torque_constant_Nm_per_A
    assert feedforward == pytest.approx(nominal_feedforward / ratio, rel=1e-12)
    plant = out["plant_truth"]["ankle"]["torque_constant_Nm_per_A"]
    assert plant == nominal.torque_constant_Nm_per_A
    metadata = read_session(record).metadata[SESSION_METADATA]
    assert metadata["device_params"] == (
        f"{path.resolve()}: ankle.torque_constant_Nm_per_A (identified from session.mcap)"
    )


@pytest.mark.parametrize("command", ["design", "simulate", "server", "up"])
def test_a_bad_device_params_file_exits_2_naming_the_file_and_field(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before anything is designed, simulated or started."""
    path = tmp_path / "device-params.toml"
    path.write_text("[bowden]\nstiffness_quadratic_N_per_m2 = 0\n", encoding="utf-8")
    assert main([command, "--device-params", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1
    assert f"{path.resolve()}: bowden.stiffness_quadratic_N_per_m2: 0 is not positive" in (
        captured.err
    )


def test_up_passes_device_params_to_the_server(tmp_path: Path) -> None:
    from biartic.cli import build_parser  # noqa: PLC0415
    from biartic.commands.up import children  # noqa: PLC0415

    path = _device_params(tmp_path, IDENTIFIED_TORQUE_CONSTANT_Nm_per_A)
    args = build_parser("up").parse_args(["up", "--headless", "--device-params", str(path)])
    (name, argv), *_ = children(args)
    assert name == "server"
    assert argv[argv.index("--device-params") + 1] == str(path.resolve())
