"""The console's part of a rig's configuration file (RIG.toml): its name, the PIN, HTTPS.

    [rig]
    name = "lab-a"
    [console]
    operator_pin = "4711"    # unlocks the controls for browsers off 127.0.0.1
    tls_certificate = "console.pem"   # HTTPS beyond loopback (`biartic lab init` writes
    tls_key = "console.key"           # both); paths relative to this file
    unlock_token_lifetime_s = 43200   # a reloaded page stays unlocked this long (12 h)

The server reads the rest of the file (server/rig_config.py) and leaves `[console]` to
this module; every error names the file and the field.
Dataflow position: start-up of the console.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from console.unlock_tokens import DEFAULT_LIFETIME_S
from contract.bus import DEFAULT_RIG, check_rig_name

PIN_MIN_CHARS = 4
_FIELDS = ("operator_pin", "tls_certificate", "tls_key", "unlock_token_lifetime_s")


class ConsoleConfigError(ValueError):
    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")
        self.path = path
        self.field = field


@dataclass(frozen=True, slots=True)
class ConsoleConfig:
    rig: str = DEFAULT_RIG
    operator_pin: str | None = None
    tls_certificate: Path | None = None
    """The console's certificate chain (PEM), resolved against the file's directory."""
    tls_key: Path | None = None
    unlock_token_lifetime_s: float = DEFAULT_LIFETIME_S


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
        if extra not in _FIELDS:
            raise ConsoleConfigError(
                path, f"console.{extra}", f"unknown field (known: {', '.join(_FIELDS)})"
            )
    pin = section.get("operator_pin")
    if pin is not None and (not isinstance(pin, str) or len(pin) < PIN_MIN_CHARS):
        raise ConsoleConfigError(
            path, "console.operator_pin", f"must be a string of at least {PIN_MIN_CHARS} characters"
        )
    certificate = _file(path, section, "tls_certificate")
    key = _file(path, section, "tls_key")
    if (certificate is None) != (key is None):
        given, missing = (
            ("tls_certificate", "tls_key") if key is None else ("tls_key", "tls_certificate")
        )
        raise ConsoleConfigError(path, f"console.{missing}", f"is needed with console.{given}")
    lifetime = section.get("unlock_token_lifetime_s", DEFAULT_LIFETIME_S)
    if (
        isinstance(lifetime, bool)
        or not isinstance(lifetime, int | float)
        or not 0 < lifetime < math.inf
    ):
        raise ConsoleConfigError(
            path, "console.unlock_token_lifetime_s", "must be a positive, finite number of seconds"
        )
    return ConsoleConfig(
        rig=name,
        operator_pin=pin,
        tls_certificate=certificate,
        tls_key=key,
        unlock_token_lifetime_s=float(lifetime),
    )


def _file(path: Path, section: dict[str, object], field: str) -> Path | None:
    """A file the section names, relative to the config file's directory; it must exist."""
    value = section.get(field)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ConsoleConfigError(path, f"console.{field}", "must be a file name (a string)")
    resolved = (path.parent / value).resolve()
    if not resolved.is_file():
        raise ConsoleConfigError(path, f"console.{field}", f"{resolved} is not a file")
    return resolved
