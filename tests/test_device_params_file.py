"""A device-parameter file: the overrides it sets, and every bad one named by file and field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.params.device_params_file import (
    FIELDS,
    DeviceParams,
    DeviceParamsError,
    load_device_params,
)

IDENTIFIED = """\
# Device parameters identified by biartic identify from session.mcap
[identification]
recording = "session.mcap"
identified_at = "2026-12-18T12:00:00Z"
experiments = ["ankle-steps", "bowden-steps", "cable-spring"]

[ankle]
motor_inertia_kg_m2 = { value = 4.1e-6, standard_error = 3e-8, source = "fitted", experiment = "ankle-steps", nrmse = 0.012 }
motor_viscous_Nm_s_per_rad = { value = 1.2e-5, standard_error = 1e-7, source = "fitted", experiment = "ankle-steps", nrmse = 0.012 }
torque_constant_Nm_per_A = { value = 0.0335, source = "data sheet" }

[bowden]
stiffness_quadratic_N_per_m2 = { value = 130000.0, standard_error = 900.0, source = "fitted", experiment = "cable-spring", nrmse = 0.01 }
motor_encoder_counts_per_rev = 2048
"""  # noqa: E501 (the inline tables are one line each, as biartic identify writes them)


def _write(tmp_path: Path, text: str, name: str = "device-params.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_an_identified_file_overrides_its_fields_and_nothing_else(tmp_path: Path) -> None:
    path = _write(tmp_path, IDENTIFIED)
    loaded = load_device_params(path)
    nominal_ankle, nominal_bowden = AnkleProsthesisParams(), BowdenActuatorParams()
    ankle, bowden = loaded.apply(nominal_ankle, nominal_bowden)
    assert ankle == dataclasses.replace(
        nominal_ankle, motor_inertia_kg_m2=4.1e-6, motor_viscous_Nm_s_per_rad=1.2e-5
    )
    assert bowden == dataclasses.replace(
        nominal_bowden, stiffness_quadratic_N_per_m2=130000.0, motor_encoder_counts_per_rev=2048
    )
    assert type(bowden.motor_encoder_counts_per_rev) is int
    assert loaded.overridden == [
        "ankle.motor_inertia_kg_m2",
        "ankle.motor_viscous_Nm_s_per_rad",
        "ankle.torque_constant_Nm_per_A",
        "bowden.stiffness_quadratic_N_per_m2",
        "bowden.motor_encoder_counts_per_rev",
    ]
    inertia = loaded.ankle["motor_inertia_kg_m2"]
    assert (inertia.standard_error, inertia.source, inertia.experiment, inertia.nrmse) == (
        3e-8,
        "fitted",
        "ankle-steps",
        0.012,
    )
    assert loaded.bowden["motor_encoder_counts_per_rev"].source == ""  # a plain number
    description = loaded.describe()
    assert description.startswith(f"{path}: ankle.motor_inertia_kg_m2, ")
    assert "bowden.stiffness_quadratic_N_per_m2" in description
    assert "(identified 2026-12-18T12:00:00Z from session.mcap)" in description
    as_dict = loaded.to_dict()
    assert as_dict["file"] == str(path)
    assert as_dict["overridden"] == {
        "ankle.motor_inertia_kg_m2": 4.1e-6,
        "ankle.motor_viscous_Nm_s_per_rad": 1.2e-5,
        "ankle.torque_constant_Nm_per_A": 0.0335,
        "bowden.stiffness_quadratic_N_per_m2": 130000.0,
        "bowden.motor_encoder_counts_per_rev": 2048,
    }
    assert as_dict["identification"] == {
        "recording": "session.mcap",
        "identified_at": "2026-12-18T12:00:00Z",
        "experiments": ["ankle-steps", "bowden-steps", "cable-spring"],
    }


def test_either_table_may_be_absent(tmp_path: Path) -> None:
    only_bowden = load_device_params(_write(tmp_path, "[bowden]\nmotor_coulomb_Nm = 0.03\n"))
    ankle, bowden = only_bowden.apply(AnkleProsthesisParams(), BowdenActuatorParams())
    assert ankle == AnkleProsthesisParams()
    assert bowden.motor_coulomb_Nm == 0.03
    empty = load_device_params(_write(tmp_path, "# nothing identified yet\n"))
    assert empty.apply(AnkleProsthesisParams(), BowdenActuatorParams()) == (
        AnkleProsthesisParams(),
        BowdenActuatorParams(),
    )
    assert empty.describe() == f"{tmp_path / 'device-params.toml'}: nothing overridden"


def test_no_file_is_the_nominal_parameters() -> None:
    defaults = load_device_params(None)
    assert defaults == DeviceParams()
    assert defaults.describe() == "defaults"
    assert defaults.to_dict() == {"file": None, "overridden": {}, "identification": {}}
    ankle, bowden = AnkleProsthesisParams(spring_stiffness_Nm_per_rad=900.0), BowdenActuatorParams()
    assert defaults.apply(ankle, bowden) == (ankle, bowden)


def test_the_file_applies_to_whatever_it_is_given(tmp_path: Path) -> None:
    loaded = load_device_params(_write(tmp_path, "[ankle]\nmotor_coulomb_Nm = 4e-3\n"))
    other = AnkleProsthesisParams(spring_stiffness_Nm_per_rad=900.0)
    ankle, _ = loaded.apply(other, BowdenActuatorParams())
    assert (ankle.spring_stiffness_Nm_per_rad, ankle.motor_coulomb_Nm) == (900.0, 4e-3)


def test_an_unquoted_date_time_is_kept_as_iso_8601(tmp_path: Path) -> None:
    text = "[identification]\nidentified_at = 2026-12-18T12:00:00Z\n"
    loaded = load_device_params(_write(tmp_path, text))
    assert loaded.identification["identified_at"] == "2026-12-18T12:00:00+00:00"


def test_the_limits_are_not_device_parameters() -> None:
    assert "current_limit_A" not in FIELDS["ankle"]
    assert "ankle_min_rad" not in FIELDS["ankle"]
    assert "current_limit_A" not in FIELDS["bowden"]
    assert FIELDS["ankle"]["ankle_encoder_counts_per_rev"] is int
    assert FIELDS["bowden"]["stiffness_linear_N_per_m"] is float


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        ("[ankle\n", "file", "is not valid TOML"),
        ("[motor]\nx = 1\n", "motor", "unknown table (known: identification, ankle, bowden)"),
        ("ankle = 3\n", "ankle", "must be a table"),
        ("[ankle]\nmotor_mass_kg = 1.0\n", "ankle.motor_mass_kg", "unknown field (known: "),
        ("[bowden]\nspring_stiffness_Nm_per_rad = 800.0\n", "bowden.spring_stiffness", "known"),
        ("[ankle]\ncurrent_limit_A = 60.0\n", "ankle.current_limit_A", "is a limit"),
        ("[ankle]\nankle_min_rad = -0.6\n", "ankle.ankle_min_rad", "is a limit"),
        ("[bowden]\ncurrent_limit_A = 60.0\n", "bowden.current_limit_A", "is a limit"),
        ("[ankle]\nmotor_coulomb_Nm = 0.0\n", "ankle.motor_coulomb_Nm", "is not positive"),
        ("[ankle]\nmotor_coulomb_Nm = -1e-3\n", "ankle.motor_coulomb_Nm", "is not positive"),
        ("[ankle]\nmotor_coulomb_Nm = nan\n", "ankle.motor_coulomb_Nm", "not a finite number"),
        ("[ankle]\nmotor_coulomb_Nm = inf\n", "ankle.motor_coulomb_Nm", "not a finite number"),
        ("[ankle]\nmotor_coulomb_Nm = true\n", "ankle.motor_coulomb_Nm", "is not a number"),
        ("[ankle]\nmotor_coulomb_Nm = '3e-3'\n", "ankle.motor_coulomb_Nm", "is not a number"),
        ("[ankle]\nmotor_coulomb_Nm = [3e-3]\n", "ankle.motor_coulomb_Nm", "is not a number"),
        (
            "[ankle]\nmotor_coulomb_Nm = { value = false }\n",
            "ankle.motor_coulomb_Nm.value",
            "is not a number",
        ),
        (
            "[ankle]\nmotor_coulomb_Nm = { source = 'fitted' }\n",
            "ankle.motor_coulomb_Nm",
            "an inline table needs a value",
        ),
        (
            "[ankle]\nmotor_coulomb_Nm = { value = 3e-3, sigma = 1e-4 }\n",
            "ankle.motor_coulomb_Nm.sigma",
            "unknown key (known: value, standard_error, source, experiment, nrmse)",
        ),
        (
            "[ankle]\nmotor_coulomb_Nm = { value = 3e-3, standard_error = -1.0 }\n",
            "ankle.motor_coulomb_Nm.standard_error",
            "is negative",
        ),
        (
            "[ankle]\nmotor_coulomb_Nm = { value = 3e-3, nrmse = 'low' }\n",
            "ankle.motor_coulomb_Nm.nrmse",
            "is not a number",
        ),
        (
            "[ankle]\nmotor_coulomb_Nm = { value = 3e-3, source = 1 }\n",
            "ankle.motor_coulomb_Nm.source",
            "is not a string",
        ),
        (
            "[ankle]\nmotor_encoder_counts_per_rev = 4096.5\n",
            "ankle.motor_encoder_counts_per_rev",
            "is not a whole number",
        ),
        (
            "[bowden]\nmotor_encoder_counts_per_rev = { value = 0 }\n",
            "bowden.motor_encoder_counts_per_rev.value",
            "is not positive",
        ),
        ("[identification]\nby = 'me'\n", "identification.by", "unknown field (known: "),
        ("[identification]\nrecording = 3\n", "identification.recording", "is not a string"),
        (
            "[identification]\nexperiments = 'ankle-steps'\n",
            "identification.experiments",
            "must be a list of strings",
        ),
    ],
)
def test_each_bad_file_names_the_file_and_field(
    tmp_path: Path, text: str, field: str, problem: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(DeviceParamsError) as caught:
        load_device_params(path)
    assert caught.value.field.startswith(field)
    assert problem in caught.value.problem
    assert str(caught.value).startswith(f"{path}: {caught.value.field}: ")


def test_an_unknown_field_lists_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(DeviceParamsError) as caught:
        load_device_params(_write(tmp_path, "[bowden]\nstiffness_N_per_m = 5400.0\n"))
    for name in ("stiffness_quadratic_N_per_m2", "stiffness_linear_N_per_m", "motor_inertia_kg_m2"):
        assert name in caught.value.problem
    assert "current_limit_A" not in caught.value.problem


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(DeviceParamsError) as caught:
        load_device_params(path)
    assert str(caught.value) == f"{path}: file: No such file or directory"


def test_a_file_that_is_not_text_is_not_toml(tmp_path: Path) -> None:
    path = tmp_path / "device-params.toml"
    path.write_bytes(b"\xff\xfe[ankle]\n")
    with pytest.raises(DeviceParamsError) as caught:
        load_device_params(path)
    assert str(caught.value).startswith(f"{path}: file: is not valid TOML")


def test_what_biartic_identify_writes_loads(tmp_path: Path) -> None:
    from datetime import UTC, datetime  # noqa: PLC0415

    from identification.device_file import Entry, Table, write_device_file  # noqa: PLC0415

    tables = {
        "ankle": Table(
            {
                "motor_inertia_kg_m2": Entry(4.1e-6, "fitted", 3e-8, "ankle-steps", 0.012),
                "torque_constant_Nm_per_A": Entry(0.0335, "data sheet"),
            },
            comments=("fitted relative to the data sheet's torque constant",),
        ),
        "bowden": Table({"stiffness_linear_N_per_m": Entry(5600.0, "fitted", 40.0)}),
    }
    path = write_device_file(
        tmp_path / "device-params.toml",
        tmp_path / "session.mcap",
        datetime(2026, 12, 18, 12, 0, tzinfo=UTC),
        ["ankle-steps", "cable-spring"],
        tables,
    )
    loaded = load_device_params(path)
    ankle, bowden = loaded.apply(AnkleProsthesisParams(), BowdenActuatorParams())
    assert (ankle.motor_inertia_kg_m2, bowden.stiffness_linear_N_per_m) == (4.1e-6, 5600.0)
    assert loaded.ankle["motor_inertia_kg_m2"].nrmse == 0.012
    assert loaded.identification == {
        "recording": "session.mcap",
        "identified_at": "2026-12-18T12:00:00Z",
        "experiments": ("ankle-steps", "cable-spring"),
    }
