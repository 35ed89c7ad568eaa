"""Dependencies point one way (STYLE.md, item 5), checked on the import statements.

contract imports nothing of the project, and drivers nothing either; server reaches the
hardware only through drivers.interfaces and the backend factory (drivers.backends),
directly and through every module it imports in turn; console and recordings are bus
clients that know only the contract (the console's "Identify" folder also runs
identification's fits, on a recordings.session_reader Session); identification reads
recordings against the data sheets (contract, recordings, drivers.params); nothing imports
the command line (biartic) but its own modules and the tests of it. Every import in every
.py file is found with `ast`, including imports inside functions and under
`if TYPE_CHECKING:`, relative imports, and string-literal `importlib.import_module(...)`
calls.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = (
    "biartic", "bench", "console", "contract", "drivers", "identification", "recordings",
    "server", "tools",
)  # fmt: skip
CONTRACT = ("contract",)


@dataclass(frozen=True)
class Rule:
    package: str
    allowed: tuple[str, ...]
    """Project modules (and their submodules) this package may import, besides itself."""


SERVER_DRIVERS = ("drivers.interfaces", "drivers.backends")
"""All of drivers the server may name: the device interfaces and the backend factory."""

RULES = (
    Rule("contract", allowed=()),
    Rule("drivers", allowed=()),
    Rule("server", allowed=(*SERVER_DRIVERS, *CONTRACT)),
    Rule("console", allowed=(*CONTRACT, "identification", "recordings.session_reader")),
    Rule("recordings", allowed=CONTRACT),
    Rule("identification", allowed=("contract", "recordings", "drivers.params")),
    Rule(
        "bench",
        allowed=(
            "contract",
            "drivers",
            "server",
            "console",
            "recordings",
            "identification",
            "bench",
        ),
    ),
)
"""bench may use anything but the command line: it starts that as a process."""


@dataclass(frozen=True)
class Import:
    file: Path
    line: int
    module: str


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve_relative(importer: str, is_package: bool, level: int, module: str | None) -> str:
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join([*base, module] if module else base)


def imports_of(source: str, path: Path, module: str) -> Iterator[tuple[int, str]]:
    """(line, absolute module) of every import in one file's source."""
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            target = (
                _resolve_relative(module, is_package, node.level, node.module)
                if node.level
                else (node.module or "")
            )
            # `from pkg import name` may import the submodule pkg.name
            for alias in node.names:
                if alias.name == "*":
                    yield node.lineno, target
                else:
                    yield node.lineno, f"{target}.{alias.name}" if target else alias.name
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (
                (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                or (
                    isinstance(node.func, ast.Name)
                    and node.func.id in {"import_module", "__import__"}
                )
            )
        ):
            yield node.lineno, node.args[0].value


def _is_within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _project_module(module: str) -> str | None:
    top = module.split(".", maxsplit=1)[0]
    return module if top in PROJECT else None


def violations(rule: Rule, found: list[Import]) -> list[str]:
    bad = []
    for imp in found:
        target = _project_module(imp.module)
        if target is None or _is_within(target, rule.package):
            continue
        # `from contract import messages` yields contract.messages; a bare `import biartic`
        # would run biartic/__init__ and so is not part of the contract either
        if not any(_is_within(target, allowed) for allowed in rule.allowed):
            bad.append(f"{imp.file.relative_to(ROOT)}:{imp.line}: imports {imp.module}")
    return bad


def _package_imports(package: str) -> list[Import]:
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        module = _module_name(path, ROOT)
        for line, name in imports_of(path.read_text(encoding="utf-8"), path, module):
            found.append(Import(path, line, name))
    return found


@pytest.mark.parametrize("rule", RULES, ids=[r.package for r in RULES])
def test_dependencies_point_one_way(rule: Rule) -> None:
    assert (ROOT / rule.package / "__init__.py").is_file()
    bad = violations(rule, _package_imports(rule.package))
    allowed = ", ".join(rule.allowed) or "nothing"
    assert not bad, f"{rule.package} may import {allowed} of the project:\n" + "\n".join(bad)


def test_the_scan_sees_the_project_imports() -> None:
    # server uses drivers: a scan that finds nothing would pass every rule
    found = {imp.module for imp in _package_imports("server")}
    assert any(_is_within(m, "drivers") for m in found)
    assert any(_is_within(m, "server") for m in found)


def _all_modules() -> dict[str, Path]:
    """Every module of the project's packages, by name."""
    modules = {}
    for package in PROJECT:
        for path in sorted((ROOT / package).rglob("*.py")):
            modules[_module_name(path, ROOT)] = path
    return modules


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the project modules it imports (a `from pkg import name` that names a
    function resolves to pkg)."""
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        targets = set()
        for _, name in imports_of(path.read_text(encoding="utf-8"), path, module):
            target = name
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target:
                targets.add(target)
        graph[module] = targets
    return graph


def chains_into_drivers(graph: dict[str, set[str]], start: str) -> list[list[str]]:
    """Import chains from `start` through the project that reach a drivers module other
    than the interfaces and the factory; the factory itself is not followed."""
    found: list[list[str]] = []
    seen = {start}
    stack = [[start]]
    while stack:
        chain = stack.pop()
        for target in sorted(graph.get(chain[-1], ())):
            if target in seen:
                continue
            seen.add(target)
            if any(_is_within(target, allowed) for allowed in SERVER_DRIVERS):
                continue  # the boundary: what lies behind it is the backends' business
            if _is_within(target, "drivers"):
                found.append([*chain, target])
                continue
            stack.append([*chain, target])
    return found


def test_server_reaches_drivers_only_through_interfaces_and_factory_transitively() -> None:
    modules = _all_modules()
    graph = _graph(modules)
    server = [m for m in modules if _is_within(m, "server")]
    assert len(server) > 20
    bad = [" -> ".join(chain) for m in server for chain in chains_into_drivers(graph, m)]
    assert not bad, "server reaches drivers past its boundary:\n" + "\n".join(bad)


def test_the_transitive_check_follows_chains_and_stops_at_the_factory() -> None:
    graph = {
        "server.a": {"server.b", "drivers.backends"},
        "server.b": {"contract.c"},
        "contract.c": {"drivers.sim.rig"},
        "drivers.backends": {"drivers.sim.backend"},
    }
    assert chains_into_drivers(graph, "server.a") == [
        ["server.a", "server.b", "contract.c", "drivers.sim.rig"]
    ]
    del graph["contract.c"]
    assert chains_into_drivers(graph, "server.a") == []


def test_nothing_but_the_command_line_and_its_tests_imports_it() -> None:
    modules = _all_modules()
    graph = _graph(modules)
    bad = sorted(
        f"{module} imports {target}"
        for module, targets in graph.items()
        if not _is_within(module, "biartic")
        for target in targets
        if _is_within(target, "biartic")
    )
    assert not bad, "\n".join(bad)


# --- the checker itself -----------------------------------------------------------------

CHECKER_CASES = [
    ("drivers/sim/x.py", "from server.control import design\n", "server.control.design"),
    ("drivers/sim/x.py", "import console.app as app\n", "console.app"),
    ("drivers/x.py", "def f():\n    import recordings\n", "recordings"),
    (
        "drivers/x.py",
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import bench\n",
        "bench",
    ),
    ("drivers/x.py", "import importlib\nimportlib.import_module('tools.fit')\n", "tools.fit"),
    ("server/x.py", "from console import viewer\n", "console.viewer"),
    ("server/x.py", "from biartic import cli\n", "biartic.cli"),
    ("server/x.py", "from drivers.sim.rig import SimulatedRig\n", "drivers.sim.rig.SimulatedRig"),
    ("server/x.py", "from drivers.params import shank_imu\n", "drivers.params.shank_imu"),
    ("bench/x.py", "from biartic.cli import main\n", "biartic.cli.main"),
    ("console/x.py", "from drivers.interfaces import ImuSample\n", "drivers.interfaces.ImuSample"),
    ("console/x.py", "import server\n", "server"),
    ("recordings/x.py", "from biartic import cli\n", "biartic.cli"),
    ("contract/x.py", "from server import params\n", "server.params"),
    ("identification/x.py", "from server.control import design\n", "server.control.design"),
    ("identification/x.py", "import console.app\n", "console.app"),
    ("identification/x.py", "from drivers.sim import plant\n", "drivers.sim.plant"),
]


def _check_source(relative: str, source: str) -> list[str]:
    path = ROOT / relative
    package = relative.split("/", maxsplit=1)[0]
    rule = next(r for r in RULES if r.package == package)
    module = _module_name(path, ROOT)
    found = [Import(path, line, name) for line, name in imports_of(source, path, module)]
    return violations(rule, found)


@pytest.mark.parametrize(("relative", "source", "module"), CHECKER_CASES)
def test_checker_reports_file_line_and_import(relative: str, source: str, module: str) -> None:
    bad = _check_source(relative, source)
    assert len(bad) == 1
    assert bad[0].startswith(f"{relative}:")
    assert bad[0].endswith(f"imports {module}")


@pytest.mark.parametrize(
    ("relative", "source"),
    [
        ("drivers/sim/x.py", "from drivers.interfaces import MotorDrive\nimport numpy\n"),
        ("drivers/sim/x.py", "from . import devices\nfrom ..params import shank_imu\n"),
        ("server/x.py", "from drivers.interfaces import RigBackend\n"),
        ("server/x.py", "from drivers.backends import open_backend\n"),
        ("server/x.py", "from contract.messages import TelemetrySample\nimport control\n"),
        ("server/x.py", "from contract import metrics\n"),
        ("server/control/x.py", "from ..normative import curves\nfrom .design import zoh\n"),
        ("console/x.py", "from contract.messages import TelemetrySample\nimport msgspec\n"),
        ("recordings/x.py", "import contract.metrics\nfrom . import writer\n"),
        (
            "identification/x.py",
            "from recordings.session_reader import Session\n"
            "from drivers.params.bowden_actuator import BowdenActuatorParams\n",
        ),
    ],
)
def test_checker_accepts_allowed_imports(relative: str, source: str) -> None:
    assert _check_source(relative, source) == []


@pytest.mark.parametrize(
    ("relative", "source", "expected"),
    [
        ("server/control/x.py", "from ..normative import curves\n", "server.normative.curves"),
        ("server/control/__init__.py", "from .design import zoh\n", "server.control.design.zoh"),
        ("server/control/__init__.py", "from .. import stack\n", "server.stack"),
        ("drivers/sim/rig.py", "from .plant import *\n", "drivers.sim.plant"),
    ],
)
def test_relative_imports_resolve_to_absolute_modules(
    relative: str, source: str, expected: str
) -> None:
    path = ROOT / relative
    assert list(imports_of(source, path, _module_name(path, ROOT))) == [(1, expected)]
