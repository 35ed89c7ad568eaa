"""The lab's files without a network: what `biartic lab init` writes, the router's
configuration and its errors, clear text kept on loopback, and refusals read from
Zenoh's log."""

from __future__ import annotations

import json
import re
import stat
from pathlib import Path

import pytest
import zenoh

from biartic.cli import main
from contract.access import SecurityEvent
from contract.bus import zenoh_config
from contract.bus_files import (
    INSECURE_NETWORK_ENV,
    BusConfigError,
    load_zenoh_config_file,
    local_endpoint,
    rig_bus_file,
)
from lab.access import Roles, access_control_json
from lab.certificates import common_name
from lab.lab_init import LabInitError, LabPlan, init_lab
from lab.refusals import RefusalReader
from lab.router_config import RouterConfigError, load_router_config
from server.rig_config import load_rig_config


def _lab(tmp_path: Path, *rigs: str) -> Path:
    directory = tmp_path / "lab"
    init_lab(LabPlan(directory, ("10.77.0.1",), rigs or ("demo",)))
    return directory


def test_lab_init_writes_a_lab_whose_secrets_only_their_owner_reads(tmp_path: Path) -> None:
    directory = _lab(tmp_path)
    for secret in ("private/ca.key", "private/router.key", "operator.json5", "rig.json5"):
        assert stat.S_IMODE((directory / secret).stat().st_mode) == 0o600, secret
    assert common_name((directory / "router.pem").read_bytes()) == "router"
    operator = json.loads((directory / "operator.json5").read_text())
    assert operator["mode"] == "client"
    assert operator["connect"]["endpoints"] == ["tls/10.77.0.1:7447"]
    rig = json.loads((directory / "rig.json5").read_text())
    assert rig["mode"] == "peer"
    assert rig["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    for name in ("operator.json5", "observer.json5", "rig.json5"):
        load_zenoh_config_file(directory / name)  # plain Zenoh configurations
    spec = load_rig_config(directory / "rig.toml")
    assert spec.rig == "demo"
    assert spec.limits.deadman_timeout_s == 2.0  # a lost operator's link stops the rig
    assert rig_bus_file(directory / "rig.toml") == (directory / "rig.json5").resolve()
    assert local_endpoint(directory / "rig.json5") == "tcp/127.0.0.1:7447"
    router = load_router_config(directory / "router.toml")
    assert router.listen == ("tls/0.0.0.0:7447",)
    assert router.roles is not None
    assert router.roles.role_of("rig-demo") == "rig"
    assert router.roles.role_of("observer") == "observer"
    with pytest.raises(LabInitError, match="already holds a lab"):
        init_lab(LabPlan(directory, ("10.77.0.1",)))


def test_lab_init_on_the_command_line_names_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["lab", "init", str(tmp_path / "a"), "--router-address", "10.0.0.1/24"]) == 2
    assert "is not a host name or IP address" in capsys.readouterr().err
    assert main(["lab", "init", str(tmp_path / "b"), "--router-address", "h", "--rig", "a b"]) == 2
    assert "rig name" in capsys.readouterr().err
    argv = ["lab", "init", str(tmp_path / "c"), "--router-address", "lab-router", "--rig", "x"]
    assert main(argv) == 0
    assert "biartic router --config" in capsys.readouterr().out


def test_several_rigs_get_a_file_pair_each(tmp_path: Path) -> None:
    directory = _lab(tmp_path, "bench-a", "bench-b")
    assert load_rig_config(directory / "rig-bench-b.toml").rig == "bench-b"
    roles = load_router_config(directory / "router.toml").roles
    assert roles is not None
    assert roles.rigs == {"bench-a": "rig-bench-a", "bench-b": "rig-bench-b"}


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("[router]\nlisten = 'tls/0.0.0.0:1'\n", "router.listen: must be a list"),
        ("[routr]\n", "routr: unknown section"),
        ("[access]\noperators = ['op']\n", r"access: needs \[tls\]"),
        ("[tls]\nca = 'ca.pem'\n", "tls.certificate: missing"),
        ("[tls]\nca = 'x.pem'\ncertificate = 'x.pem'\nkey = 'x.pem'\n", "no such file"),
        ("[router]\nlisten = ['tcp/10.0.0.1:7447']\n", "leaves this machine in clear text"),
        ("not toml [", "not TOML"),
    ],
)
def test_a_broken_router_file_is_named(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "router.toml"
    path.write_text(text)
    (tmp_path / "ca.pem").write_text("a certificate")
    with pytest.raises(RouterConfigError, match=problem):
        load_router_config(path)


def test_the_router_file_needs_tls_on_every_link_and_one_role_per_name(tmp_path: Path) -> None:
    directory = _lab(tmp_path)
    with pytest.raises(RouterConfigError, match="with \\[tls\\] every link is tls/"):
        load_router_config(directory / "router.toml", ("tcp/127.0.0.1:7447",))
    with pytest.raises(ValueError, match="more than one role"):
        Roles(rigs={"demo": "operator"}, operators=("operator",), observers=())


def test_an_observer_may_query_only_what_it_must(tmp_path: Path) -> None:
    acl = access_control_json(
        Roles(rigs={"demo": "rig-demo"}, operators=("op",), observers=("ob",))
    )
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}  # type: ignore[attr-defined]
    assert rules["observer-query"]["key_exprs"] == [
        "biartic/*/description", "biartic/*/design", "biartic/*/estop",
    ]  # fmt: skip
    assert rules["rig-demo"]["key_exprs"] == ["biartic/demo/**"]


def test_clear_text_stays_on_loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    zenoh_config(connect=["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447"])
    with pytest.raises(
        BusConfigError, match=re.escape("tcp/192.168.1.20:7447 leaves this machine")
    ):
        zenoh_config(connect=["tcp/192.168.1.20:7447"])
    with pytest.raises(BusConfigError, match=re.escape("tcp/0.0.0.0:7447 leaves this machine")):
        zenoh_config(listen=["tcp/0.0.0.0:7447"])
    zenoh_config(connect=["tls/192.168.1.20:7447"])
    monkeypatch.setenv(INSECURE_NETWORK_ENV, "1")
    zenoh_config(listen=["tcp/0.0.0.0:7447"])


def test_the_server_refuses_clear_text_beyond_loopback(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["server", "--sim", "--listen", "tcp/0.0.0.0:7447"]) == 2
    assert "leaves this machine in clear text" in capsys.readouterr().err


def test_a_broken_zenoh_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "bad.json5"
    path.write_text("{ mode: 'client', connect: { endpoints: [")
    with pytest.raises(BusConfigError, match=re.escape("bad.json5: not a Zenoh configuration")):
        load_zenoh_config_file(path)
    path.write_text("{ mode: 'router' }")
    with pytest.raises(BusConfigError, match="a biartic process is a peer or a client"):
        load_zenoh_config_file(path)
    path.write_text("{ mode: 'client', connect: { endpoints: ['tcp/10.0.0.9:7447'] } }")
    with pytest.raises(BusConfigError, match=re.escape("connect/endpoints: tcp/10.0.0.9:7447")):
        load_zenoh_config_file(path)
    with pytest.raises(BusConfigError, match="no such Zenoh configuration file"):
        load_zenoh_config_file(tmp_path / "missing.json5")
    path.write_text("{ mode: 'client', connect: { endpoints: ['tcp/127.0.0.1:7447'] } }")
    config = load_zenoh_config_file(path)
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert isinstance(config, zenoh.Config)


_ALLOWED = (
    "\x1b[2m2026-12-18T17:29:02.25Z\x1b[0m \x1b[35mTRACE\x1b[0m rx-1 zenoh::net::routing::"
    "interceptor::access_control: 9a91 on Interface(eth1)+CertCommonName(observer)+"
    "Transport(Tls)+9a91 is authorized to Query (ingress) on biartic/demo/estop\n"
)
_DENIED_CACHED = (
    "TRACE rx-1 zenoh::net::routing::interceptor::access_control: Using cached result: "
    "9a91 is unauthorized to Query (ingress) on biartic/demo/command\n"
)


def test_refusals_name_the_certificate_and_are_not_a_flood() -> None:
    now = [100.0]
    told: list[tuple[str | None, SecurityEvent]] = []
    reader = RefusalReader(lambda rig, event: told.append((rig, event)), clock_s=lambda: now[0])
    assert reader.line(_ALLOWED) is True  # the access control's own lines stay out of the log
    assert told == []
    for _ in range(50):
        reader.line(_DENIED_CACHED)
    assert reader.refusals == 50
    assert len(told) == 1
    rig, event = told[0]
    assert rig == "demo"
    assert event.kind == "refused"
    assert event.client == "observer on eth1"
    assert "Query (ingress) on biartic/demo/command" in event.detail
    now[0] += 1.5
    reader.line(_DENIED_CACHED)
    assert "49 more like it held back" in told[-1][1].detail
    warning = "WARN acc-0 zenoh_link_tls::unicast: peer sent no certificates.\n"
    assert reader.line(warning) is False  # the warning stays in the log too
    assert told[-1][0] is None  # every rig hears of it
    assert "a TLS link (peer sent no certificates)" in told[-1][1].detail


def test_the_router_prints_itself_for_zenohd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    directory = _lab(tmp_path)
    assert main(["router", "--config", str(directory / "router.toml"), "--print-zenoh-config"]) == 0
    printed = tmp_path / "zenohd.json5"
    printed.write_text(capsys.readouterr().out)
    config = zenoh.Config.from_file(str(printed))
    assert json.loads(config.get_json("mode")) == "router"
    assert json.loads(config.get_json("access_control/default_permission")) == "deny"
    assert json.loads(config.get_json("transport/link/tls/enable_mtls")) is True


def test_up_with_the_labs_rig_file_keeps_console_and_recorder_on_loopback(tmp_path: Path) -> None:
    from biartic.cli import build_parser  # noqa: PLC0415
    from biartic.commands.up import children  # noqa: PLC0415

    directory = _lab(tmp_path)
    argv = ["up", "--config", str(directory / "rig.toml"), "--record", "--host", "10.77.0.1"]
    plan = dict(children(build_parser("up").parse_args(argv)))
    assert "--listen" not in plan["server"]  # the server's endpoints are its file's
    for name in ("console", "recorder"):
        assert plan[name][plan[name].index("--connect") + 1] == "tcp/127.0.0.1:7447"
    assert plan["console"][plan["console"].index("--host") + 1] == "10.77.0.1"


def _first_verdict(action: str, key: str, verdict: str = "unauthorized") -> str:
    return (
        "TRACE rx-1 zenoh::net::routing::interceptor::access_control: 77ab on Interface(lo)+"
        f"CertCommonName(observer)+Transport(Tls)+77ab is {verdict} to {action} (ingress) "
        f"on {key}\n"
    )


def test_a_declaration_is_not_a_refusal_a_lone_denied_message_is() -> None:
    now = [10.0]
    told: list[SecurityEvent] = []
    reader = RefusalReader(lambda rig, event: told.append(event), clock_s=lambda: now[0])
    # subscribing: the access control weighs every kind of message on the key at once
    for action in ("Declare/Undeclare Subscriber", "Query", "Reply", "Put", "Delete"):
        verdict = "authorized" if action.startswith("Declare") else "unauthorized"
        reader.line(_first_verdict(action, "biartic/demo/status", verdict))
    now[0] += 1.0
    reader.flush()
    assert told == []
    # a query actually sent, denied the first time: one verdict, alone
    reader.line(_first_verdict("Query", "biartic/demo/command"))
    assert told == []  # it waits for a burst that does not come
    now[0] += 0.1
    reader.flush()
    assert [e.detail.split(":")[0] for e in told] == [
        "refused Query (ingress) on biartic/demo/command"
    ]
