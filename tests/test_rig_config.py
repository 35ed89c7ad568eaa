"""RIG.toml: a good file becomes a RigSpec; every bad one names the file and the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.rig_config import RigConfigError, load_rig_config

GOOD = """
[rig]
name = "lab-a"
drivers = "sim"
[params]
kappa = 0.5
user_mass_kg = 72
[safety]
deadman_timeout_s = 2.0
bowden_force_limit_N = 1500
stall_limit_s = 0.05
[sim]
seed = 7
mismatch = 0.1
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_good_file_sets_rig_params_limits_and_sim(tmp_path: Path) -> None:
    spec = load_rig_config(_write(tmp_path, GOOD))
    assert spec.rig == "lab-a"
    assert spec.params.kappa == 0.5
    assert spec.params.user_mass_kg == 72.0
    assert spec.limits.deadman_timeout_s == 2.0
    assert spec.limits.bowden_force_limit_N == 1500
    assert spec.limits.stall_limit_s == 0.05
    assert spec.drivers == "sim"
    assert (spec.seed, spec.mismatch) == (7, 0.1)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[rig]\nname = 'has space'\n", "rig.name"),
        ("[rig]\ndrivers = 'usb'\n", "rig.drivers"),
        ("[rig]\ndrivers = 3\n", "rig.drivers"),
        ("[safety]\nstall_limit_s = 0\n", "safety.stall_limit_s"),
        ("[safety]\nstall_limit_s = nan\n", "safety.stall_limit_s"),
        ("[rig]\ncolour = 'red'\n", "rig.colour"),
        ("[params]\nkappa = 1.7\n", "params.kappa"),
        ("[params]\nkappa = 'high'\n", "params.kappa"),
        ("[params]\nthrust = 1\n", "params.thrust"),
        ("[safety]\nbowden_force_limit_N = -5\n", "safety.bowden_force_limit_N"),
        ("[safety]\nmax_consecutive_overruns = 0\n", "safety.max_consecutive_overruns"),
        ("[safety]\nspeed_limit = 3\n", "safety.speed_limit"),
        ("[sim]\nmismatch = 0.9\n", "sim.mismatch"),
        ("[sim]\nseed = -1\n", "sim.seed"),
        ("[motors]\nx = 1\n", "motors"),
        ("params = 3\n", "params"),
        ("[params\nkappa = 0.3\n", "file"),
        ("[devices]\nfile = 'device-params.toml'\n", "devices.file"),
        ("[devices]\nparams = 3\n", "devices.params"),
        ("[devices]\nparams = ''\n", "devices.params"),
        ("devices = 'device-params.toml'\n", "devices"),
    ],
)
def test_each_bad_file_names_the_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(RigConfigError) as caught:
        load_rig_config(path)
    assert caught.value.field == field
    assert str(path) in str(caught.value)


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(RigConfigError, match=r"rig\.toml"):
        load_rig_config(tmp_path / "rig.toml")


def test_the_console_reads_its_name_and_pin_from_the_same_file(tmp_path: Path) -> None:
    from console.console_config import ConsoleConfigError, load_console_config  # noqa: PLC0415

    path = tmp_path / "RIG.toml"
    path.write_text('[rig]\nname = "lab-a"\n[console]\noperator_pin = "4711"\n')
    config = load_console_config(path)
    assert (config.rig, config.operator_pin) == ("lab-a", "4711")
    load_rig_config(path)  # the server accepts the console's section and leaves it alone
    path.write_text('[console]\noperator_pin = "12"\n')
    with pytest.raises(ConsoleConfigError, match=r"RIG.toml: console.operator_pin: .*4 char"):
        load_console_config(path)
    path.write_text('[console]\npin = "1234"\n')
    with pytest.raises(ConsoleConfigError, match=r"console.pin: unknown field"):
        load_console_config(path)


def test_devices_params_is_a_file_beside_the_config(tmp_path: Path) -> None:
    (tmp_path / "lab").mkdir()
    params = tmp_path / "lab" / "device-params.toml"
    params.write_text("[ankle]\nmotor_coulomb_Nm = 4e-3\n", encoding="utf-8")
    spec = load_rig_config(_write(tmp_path, '[devices]\nparams = "lab/device-params.toml"\n'))
    assert spec.device_params_file == params.resolve()
    assert load_rig_config(_write(tmp_path, GOOD)).device_params_file is None


def test_a_missing_devices_params_file_is_named(tmp_path: Path) -> None:
    path = _write(tmp_path, '[devices]\nparams = "identified.toml"\n')
    with pytest.raises(RigConfigError) as caught:
        load_rig_config(path)
    assert caught.value.field == "devices.params"
    assert str(caught.value).startswith(f"{path}: devices.params: ")
    assert str(tmp_path / "identified.toml") in str(caught.value)


def test_a_bad_devices_params_file_names_both_files_and_its_field(tmp_path: Path) -> None:
    params = tmp_path / "device-params.toml"
    params.write_text("[ankle]\nmotor_coulomb_Nm = -1.0\n", encoding="utf-8")
    path = _write(tmp_path, '[devices]\nparams = "device-params.toml"\n')
    with pytest.raises(RigConfigError) as caught:
        load_rig_config(path)
    assert caught.value.field == "devices.params"
    message = str(caught.value)
    assert message.startswith(f"{path}: devices.params: {params}: ankle.motor_coulomb_Nm: ")
    assert "is not positive" in message
