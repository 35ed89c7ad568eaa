"""The console's part of a rig's configuration file (RIG.toml): its name and the PIN.

    [rig]
    name = "lab-a"
    [console]
    operator_pin = "4711"    # unlocks the controls for browsers off 127.0.0.1

The server reads the rest of the file (server/rig_config.py) and leaves `[console]` to
this module; every error names the file and the field.
Dataflow position: start-up of the console.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from contract.bus import DEFAULT_RIG, check_rig_name

PIN_MIN_CHARS = 4


class ConsoleConfigError(ValueError):
    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")
        self.path = path
        self.field = field


@dataclass(frozen=True, slots=True)
class ConsoleConfig:
    rig: str = DEFAULT_RIG
    operator_pin: str | None = None


def load_console_config(path: Path) -> ConsoleConfig:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ConsoleConfigError(path, "file", error.strerror or str(error)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConsoleConfigError(path, "file", f"is not valid TOML ({error})") from None
    rig = document.get("rig", {})
    name = rig.get("name", DEFAULT_RIG) if isinstance(rig, dict) else DEFAULT_RIG
    if not isinstance(name, str):
        raise ConsoleConfigError(path, "rig.name", "must be a string")
    try:
        check_rig_name(name)
    except ValueError as error:
        raise ConsoleConfigError(path, "rig.name", str(error)) from None
    section = document.get("console", {})
    if not isinstance(section, dict):
        raise ConsoleConfigError(path, "console", "must be a table, e.g. [console]")
    for extra in section:
        if extra != "operator_pin":
            raise ConsoleConfigError(
                path, f"console.{extra}", "unknown field (known: operator_pin)"
            )
    pin = section.get("operator_pin")
    if pin is not None and (not isinstance(pin, str) or len(pin) < PIN_MIN_CHARS):
        raise ConsoleConfigError(
            path, "console.operator_pin", f"must be a string of at least {PIN_MIN_CHARS} characters"
        )
    return ConsoleConfig(rig=name, operator_pin=pin)
