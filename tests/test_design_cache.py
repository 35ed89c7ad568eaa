"""Controller designs on disk (server/control/design_cache.py): exact, keyed, robust.

A loaded design equals a fresh one field for field, bit for bit; every input is in the
key; a corrupt or unreadable file is designed again and rewritten; an unwritable
directory costs the file, not the design; the directory follows XDG_CACHE_HOME.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from server.control.design import DesignTargets, SeaDesign, design_sea_controller
from server.control.design_cache import (
    CacheOutcome,
    DesignCache,
    decode_design,
    default_directory,
    encode_design,
)
from server.control.sea_model import SeaModel
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.stack import ControllerKind, ControllerOptions, build_controllers

MODELS = {
    "ankle": SeaModel.ankle(AnkleProsthesisParams()),
    "bowden": SeaModel.bowden(BowdenActuatorParams()),
}
TARGETS = DesignTargets()
HEAVY = ("control", "scipy", "matplotlib")


@pytest.fixture(scope="module", params=sorted(MODELS))
def fresh(request: pytest.FixtureRequest) -> SeaDesign:
    """Designed in this process (and kept in its memory), never read from a file."""
    return design_sea_controller(MODELS[str(request.param)], TARGETS)


def _files(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.json"))


def test_a_loaded_design_equals_a_fresh_one_exactly(fresh: SeaDesign, tmp_path: Path) -> None:
    model = fresh.model
    DesignCache(tmp_path).design(model, TARGETS)
    cache = DesignCache(tmp_path)
    loaded = cache.design(model, TARGETS)
    assert cache.outcomes == {model.name: CacheOutcome.HIT}
    assert loaded is not fresh
    assert loaded == fresh
    for field in dataclasses.fields(SeaDesign):  # == on floats: bit for bit (none is NaN)
        assert getattr(loaded, field.name) == getattr(fresh, field.name), field.name
    assert loaded.to_dict() == fresh.to_dict()


def test_encoding_round_trips_through_json(fresh: SeaDesign) -> None:
    assert decode_design(json.loads(json.dumps(encode_design(fresh)))) == fresh


def test_the_first_use_misses_and_writes_one_file_per_design(tmp_path: Path) -> None:
    cache = DesignCache(tmp_path)
    for model in MODELS.values():
        cache.design(model, TARGETS)
    assert cache.outcomes == {"ankle": CacheOutcome.MISS, "bowden": CacheOutcome.MISS}
    assert cache.errors == []
    files = _files(tmp_path)
    assert len(files) == 2
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary files were renamed
    report = cache.report()
    assert report == {"directory": str(tmp_path), "ankle": "miss", "bowden": "miss"}


def test_every_input_is_part_of_the_key(tmp_path: Path) -> None:
    model = MODELS["ankle"]
    params = AnkleProsthesisParams()
    variants: list[tuple[object, ...]] = [
        (),
        (params,),
        (dataclasses.replace(params, current_noise_A=0.03),),
        (params, ControllerKind.FF_PISF, ControllerOptions()),
        (params, ControllerKind.FF_PISF, ControllerOptions.paper()),
    ]
    for depends_on in variants:
        cache = DesignCache(tmp_path)
        cache.design(model, TARGETS, depends_on)
        assert cache.outcomes == {"ankle": CacheOutcome.MISS}, depends_on
    assert len(_files(tmp_path)) == len(variants)
    for depends_on in variants:  # and each finds its own file again
        cache = DesignCache(tmp_path)
        cache.design(model, TARGETS, depends_on)
        assert cache.outcomes == {"ankle": CacheOutcome.HIT}, depends_on


@pytest.mark.parametrize(
    "damage",
    [
        b"",
        b"{not json",
        b"\xff\xfe\x00",
        b'{"inputs": {}, "design": {}}',
        b"[1, 2, 3]",
    ],
)
def test_a_corrupt_file_is_designed_again_and_rewritten(tmp_path: Path, damage: bytes) -> None:
    model = MODELS["bowden"]
    expected = DesignCache(tmp_path).design(model, TARGETS)
    (path,) = _files(tmp_path)
    path.write_bytes(damage)
    cache = DesignCache(tmp_path)
    assert cache.design(model, TARGETS) == expected
    assert cache.outcomes == {"bowden": CacheOutcome.REPLACED}
    again = DesignCache(tmp_path)
    assert again.design(model, TARGETS) == expected
    assert again.outcomes == {"bowden": CacheOutcome.HIT}


def test_a_stored_value_of_the_wrong_type_is_designed_again(tmp_path: Path) -> None:
    model = MODELS["ankle"]
    DesignCache(tmp_path).design(model, TARGETS)
    (path,) = _files(tmp_path)
    stored = json.loads(path.read_text())
    stored["design"]["prefilter"] = "0.13"
    path.write_text(json.dumps(stored))
    cache = DesignCache(tmp_path)
    cache.design(model, TARGETS)
    assert cache.outcomes == {"ankle": CacheOutcome.REPLACED}


def test_an_unwritable_directory_costs_the_file_not_the_design(tmp_path: Path) -> None:
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    cache = DesignCache(blocked / "designs")
    design = cache.design(MODELS["ankle"], TARGETS)
    assert design == design_sea_controller(MODELS["ankle"], TARGETS)
    assert cache.outcomes == {"ankle": CacheOutcome.MISS}
    assert len(cache.errors) == 1
    assert "errors" in cache.report()


def test_the_directory_follows_xdg_cache_home(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_directory() == tmp_path / "biartic" / "designs"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # the XDG spec says: ignore it
    assert default_directory() == Path.home() / ".cache" / "biartic" / "designs"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_directory() == Path.home() / ".cache" / "biartic" / "designs"


def test_build_controllers_uses_the_cache_for_ff_pisf_only(tmp_path: Path) -> None:
    ankle, bowden = AnkleProsthesisParams(), BowdenActuatorParams()
    for outcome in ("miss", "hit"):
        cache = DesignCache(tmp_path)
        build_controllers(
            ControllerKind.FF_PISF, ControllerOptions(), ankle, bowden, TARGETS, cache
        )
        assert cache.report() == {"directory": str(tmp_path), "ankle": outcome, "bowden": outcome}
    pid = DesignCache(tmp_path / "pid")
    build_controllers(ControllerKind.PID, ControllerOptions(), ankle, bowden, TARGETS, pid)
    assert pid.outcomes == {}
    assert not (tmp_path / "pid").exists()


def test_a_warm_loop_process_imports_nothing_heavy(tmp_path: Path) -> None:
    """What the spawned loop process imports to build its rig, with the designs on disk."""
    RigLoop(RigSpec(design_cache=tmp_path), lambda event: None)  # designs here, stores them
    script = (
        "import sys\n"
        "from pathlib import Path\n"
        "from server.loop_process import run_loop_process\n"
        "from server.rig_loop import RigLoop\nfrom server.rig_spec import RigSpec\n"
        f"loop = RigLoop(RigSpec(design_cache=Path({str(tmp_path)!r})), lambda event: None)\n"
        "print(loop.designs.report()['ankle'])\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.splitlines() == ["hit", "[]"]


def test_the_server_command_imports_nothing_heavy() -> None:
    """The parent process of `biartic server`: its parser and everything it runs."""
    script = (
        "import sys\n"
        "from biartic.cli import build_parser\n"
        "build_parser('server')\n"
        "import server.app, server.loop_process\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {(*HEAVY, 'viser')!r}))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.strip() == "[]"


def test_two_device_parameter_files_are_two_designs_each(tmp_path: Path) -> None:
    """The device parameters the loop runs with are part of each design's key, even
    those the design model leaves out (Coulomb friction: no new design to compute)."""
    cache = tmp_path / "designs"
    files = []
    for name, coulomb_Nm in (("a", 4e-3), ("b", 5e-3)):
        path = tmp_path / f"{name}.toml"
        path.write_text(f"[ankle]\nmotor_coulomb_Nm = {coulomb_Nm!r}\n", encoding="utf-8")
        files.append(path)
    outcomes = []
    for path in (*files, files[0]):
        loop = RigLoop(RigSpec(design_cache=cache, device_params_file=path), lambda event: None)
        loop.close()
        outcomes.append(dict(loop.designs.outcomes))
    miss, hit = CacheOutcome.MISS, CacheOutcome.HIT
    assert outcomes == [
        {"ankle": miss, "bowden": miss},
        {"ankle": miss, "bowden": hit},  # the Bowden actuator's parameters are the same
        {"ankle": hit, "bowden": hit},
    ]
    assert len(_files(cache)) == 3
