"""A rig's configuration file (RIG.toml): which drivers, which parameters, which limits.

    [rig]
    name = "lab-a"           # the <rig> of biartic/<rig>/...
    type = "bypass"          # the rig type (server/rig_types.py): "bypass" or "testrobot"
    drivers = "sim"          # the backend (drivers/backends.py): "sim" or "can"
    [params]                 # any of the operator parameters (server/params.py)
    kappa = 0.3
    [safety]                 # any field of server.safety.SafetyLimits
    deadman_timeout_s = 2.0
    [sim]
    seed = 1
    mismatch = 0.0
    [devices]                # a lab's own device parameters instead of the nominal ones
    params = "device-params.toml"   # relative to this file (drivers/params/device_params_file.py)
    [bus]                    # on a lab network: the server's Zenoh configuration
    zenoh_config = "rig.json5"      # (`biartic lab init`; contract/bus_files.py)
    [console]                # read by `biartic console --config` (the operator PIN)
    operator_pin = "4711"
    [can.master]             # the CAN rig, for drivers = "can": drivers/can/config.py,
    node_id = 127            # examples/rig-emulated.toml
    [testrobot]              # a rig type's own section, named after it, for that type only
    seed = 1                 # (server/testrobot/settings.py; examples/testrobot.toml)

`[params]` are the rig type's own (its parameter table).

Every error names the file and the field. Dataflow position: start-up of the server.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from contract.bus import check_rig_name
from contract.rig_types import UnknownRigTypeError
from drivers.backends import (
    CanConfig,
    CanConfigError,
    DeviceParamsError,
    load_can_config,
    load_device_params,
)
from server.params import ParamUpdateError, apply_update
from server.rig_spec import RigSpec
from server.rig_type import RigType
from server.rig_types import RIG_TYPES, rig_type
from server.safety import SafetyLimits

_SECTIONS = {"rig", "params", "safety", "sim", "devices", "console", "can", "bus"}
"""`[console]` (the operator PIN) is the console's to read: console/console_config.py;
`[bus]` (the lab's Zenoh configuration) the bus's: contract/bus_files.py."""


class RigConfigError(ValueError):
    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")
        self.path = path
        self.field = field


def load_rig_config(path: Path) -> RigSpec:
    """The RigSpec a config file describes; raises RigConfigError naming file and field."""
    document = _read_document(path)
    name, kind, drivers = _rig_section(path, dict(document.get("rig", {})))
    settings = _rig_type_section(path, kind, document)
    table = kind.table(settings)
    params = kind.default_params()
    if document.get("params"):
        try:
            params = apply_update(params, dict(document["params"]), table)
        except ParamUpdateError as error:
            field, problem = next(iter(error.problems.items()))
            raise RigConfigError(path, f"params.{field}", problem) from None
    limits = _dataclass_section(path, "safety", SafetyLimits, document.get("safety", {}))
    seed, mismatch = _sim_section(path, dict(document.get("sim", {})))
    can = _can_section(path, document.get("can"), drivers)
    device_params_file = _devices_section(path, dict(document.get("devices", {})))
    spec = RigSpec(
        rig=name,
        rig_type=kind.name,
        rig_settings=settings,
        param_table=table,
        drivers=drivers,
        can=can,
        params=params,
        limits=limits,
        seed=seed,
        mismatch=mismatch,
        config_file=path.resolve(),
        device_params_file=device_params_file,
    )
    try:
        kind.check_spec(spec)
    except ValueError as error:
        raise RigConfigError(path, "rig", str(error)) from None
    return spec


def _rig_type_section(
    path: Path, kind: RigType, document: dict[str, dict[str, object]]
) -> object | None:
    """The rig type's own section (`[testrobot]`), decoded by the rig type; another
    type's section is an error."""
    for other in RIG_TYPES.values():
        if other.name != kind.name and other.name in document:
            raise RigConfigError(
                path, other.name, f"is for rig type {other.name!r}; this rig is {kind.name!r}"
            )
    if kind.settings_from_toml is None:
        return None
    try:
        settings: object = kind.settings_from_toml(dict(document.get(kind.name, {})))
    except ValueError as error:
        raise RigConfigError(path, kind.name, str(error)) from None
    return settings


def _devices_section(path: Path, devices: dict[str, object]) -> Path | None:
    """`[devices] params`: the device-parameter file, relative to this file's folder,
    loaded once here so that a bad one fails at start-up naming both files."""
    params = devices.pop("params", None)
    for extra in devices:
        raise RigConfigError(path, f"devices.{extra}", "unknown field (known: params)")
    if params is None:
        return None
    if not isinstance(params, str) or not params:
        raise RigConfigError(path, "devices.params", "must be the path of a file, as a string")
    file = (path.parent / params).resolve()
    if not file.is_file():
        raise RigConfigError(path, "devices.params", f"{file} does not exist or is not a file")
    try:
        load_device_params(file)
    except DeviceParamsError as error:
        raise RigConfigError(path, "devices.params", str(error)) from None
    return file


def _can_section(path: Path, can: dict[str, object] | None, drivers: str) -> CanConfig | None:
    """The `[can]` table, its DBC relative to the file; required by drivers = "can"."""
    if can is None:
        if drivers == "can":
            raise RigConfigError(path, "can", 'missing: drivers = "can" needs a [can] table')
        return None
    try:
        return load_can_config(can, path.parent)
    except CanConfigError as error:
        raise RigConfigError(path, error.field, error.problem) from None


def _read_document(path: Path) -> dict[str, dict[str, object]]:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise RigConfigError(path, "file", error.strerror or str(error)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise RigConfigError(path, "file", f"is not valid TOML ({error})") from None
    sections = _SECTIONS | {t.name for t in RIG_TYPES.values() if t.settings_from_toml}
    for section, body in document.items():
        if section not in sections:
            known = ", ".join(sorted(sections))
            raise RigConfigError(path, section, f"unknown section (known: {known})")
        if not isinstance(body, dict):
            raise RigConfigError(path, section, f"must be a table, e.g. [{section}]")
    return document


def _rig_section(path: Path, rig: dict[str, object]) -> tuple[str, RigType, str]:
    name = rig.pop("name", "demo")
    if not isinstance(name, str):
        raise RigConfigError(path, "rig.name", "must be a string")
    try:
        check_rig_name(name)
    except ValueError as error:
        raise RigConfigError(path, "rig.name", str(error)) from None
    type_name = rig.pop("type", "bypass")
    if not isinstance(type_name, str):
        raise RigConfigError(path, "rig.type", "must be a string")
    try:
        kind = rig_type(type_name)
    except UnknownRigTypeError as error:
        raise RigConfigError(path, "rig.type", str(error)) from None
    drivers = rig.pop("drivers", kind.drivers[0])
    if not isinstance(drivers, str) or drivers not in kind.drivers:
        known = ", ".join(kind.drivers)
        raise RigConfigError(
            path, "rig.drivers", f"{drivers!r} is not one of {known} (rig type {kind.name!r})"
        )
    for extra in rig:
        raise RigConfigError(path, f"rig.{extra}", "unknown field (known: name, type, drivers)")
    return name, kind, drivers


def _sim_section(path: Path, sim: dict[str, object]) -> tuple[int, float]:
    seed = sim.pop("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RigConfigError(path, "sim.seed", "must be a non-negative whole number")
    mismatch = sim.pop("mismatch", 0.0)
    if (
        isinstance(mismatch, bool)
        or not isinstance(mismatch, int | float)
        or not 0.0 <= mismatch <= 0.5
    ):
        raise RigConfigError(path, "sim.mismatch", "must be a number in [0, 0.5]")
    for extra in sim:
        raise RigConfigError(path, f"sim.{extra}", "unknown field (known: seed, mismatch)")
    return seed, float(mismatch)


def _dataclass_section(
    path: Path, section: str, cls: type[SafetyLimits], values: dict[str, object]
) -> SafetyLimits:
    known = {f.name for f in dataclasses.fields(cls)}
    for name in values:
        if name not in known:
            raise RigConfigError(
                path, f"{section}.{name}", f"unknown field (known: {', '.join(sorted(known))})"
            )
    try:
        return cls(**values)  # type: ignore[arg-type]
    except (TypeError, ValueError) as error:
        message = str(error)
        field = next((name for name in values if message.startswith(name)), "")
        raise RigConfigError(path, f"{section}.{field}" if field else section, message) from None
