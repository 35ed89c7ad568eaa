"""Who may do what on a lab network: a real router with the lab's access control, a real
server with the rig's file, and clients from the operator's and observer's files, all on
loopback over TLS with the certificates `biartic lab init` wrote."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest
import zenoh

from console.rig_client import RigClient
from contract.bus import RigKeys
from contract.messages import Status
from lab.lab_init import LabPlan, init_lab
from tests.lab_processes import Lab, make_lab, running_lab_server, running_router
from tests.process_helpers import wait_until

QUERY_TIMEOUT_S = 3.0


def _ask(
    session: zenoh.Session, key: str, payload: object | None = None
) -> list[dict[str, object]]:
    """Every reply's JSON; an empty list when the query was dropped on the way."""
    body = None if payload is None else json.dumps(payload).encode()
    answers = []
    for reply in session.get(key, payload=body, timeout=QUERY_TIMEOUT_S):
        sample = reply.ok if reply.ok is not None else reply.err
        assert sample is not None
        answers.append(json.loads(sample.payload.to_bytes()))
    return answers


def _status(session: zenoh.Session, rig: str) -> Status:
    statuses: list[Status] = []
    subscriber = session.declare_subscriber(
        RigKeys(rig).status,
        lambda s: statuses.append(msgspec.json.decode(s.payload.to_bytes(), type=Status)),
    )
    try:
        wait_until(lambda: statuses, 20.0, f"a status of {rig}")
        return statuses[-1]
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]


def _kappa(operator: zenoh.Session, rig: str) -> float:
    (params,) = _ask(operator, RigKeys(rig).params)
    kappa = params["kappa"]
    assert isinstance(kappa, dict)
    return float(kappa["value"])


def _wait_for_server(session: zenoh.Session, rig: str) -> None:
    key = RigKeys(rig).alive
    wait_until(
        lambda: any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0)),
        30.0,
        f"{rig}'s server across the router",
    )


def test_observer_and_a_stranger_are_refused_an_operator_is_not(tmp_path: Path) -> None:
    lab = make_lab(tmp_path / "lab")
    keys = RigKeys("demo")
    with running_router(lab) as router, running_lab_server(lab, "demo") as server:
        operator, observer = lab.session("operator"), lab.session("observer")
        try:
            _wait_for_server(operator, "demo")
            _wait_for_server(observer, "demo")  # an observer sees the rig ...
            kappa = _kappa(operator, "demo")
            # ... and may not change it: its requests never reach the server
            assert _ask(observer, keys.params, {"kappa": 0.42}) == []
            assert _ask(observer, keys.command, {"command": "start"}) == []
            watcher = RigClient(
                "demo", (), "observer-console", zenoh_config_file=lab.client_file("observer")
            )
            try:
                wait_until(
                    lambda: watcher.server_alive, 20.0, "the observer's console sees the rig"
                )
                refused = watcher.command("start")
                assert refused is None
                assert watcher.no_answer().startswith("refused:")
            finally:
                watcher.close()
            assert _kappa(operator, "demo") == kappa
            assert _status(observer, "demo").state == "idle"
            router.wait_line(r"refused Query \(ingress\) on biartic/demo/params.*observer")
            server.wait_line(r"security: refused \(router\): .*biartic/demo/command.*observer")
            # the operator may
            (reply,) = _ask(operator, keys.params, {"kappa": 0.42})
            assert reply["kappa"] == {"value": 0.42} or _kappa(operator, "demo") == 0.42
            (started,) = _ask(operator, keys.command, {"command": "start"})
            assert started["ok"] is True
            wait_until(lambda: _status(observer, "demo").state == "running", 20.0, "running")
            # E-STOP is open to every authenticated client
            (stopped,) = _ask(observer, keys.estop)
            assert stopped["ok"] is True
            assert stopped["state"] == "estop"
        finally:
            operator.close()  # type: ignore[no-untyped-call]
            observer.close()  # type: ignore[no-untyped-call]


def _without_certificate(lab: Lab, tmp_path: Path) -> Path:
    config = json.loads(lab.client_file("operator").read_text())
    tls = config["transport"]["link"]["tls"]
    del tls["connect_certificate_base64"], tls["connect_private_key_base64"]
    tls["enable_mtls"] = False
    path = tmp_path / "stranger.json5"
    path.write_text(json.dumps(config))
    return path


def _from_another_lab(lab: Lab, tmp_path: Path) -> Path:
    other = tmp_path / "other-lab"
    init_lab(LabPlan(other, ("127.0.0.1",), port=lab.plan.port))
    return other / "operator.json5"


@pytest.mark.parametrize("stranger", [_without_certificate, _from_another_lab])
def test_a_client_without_the_labs_certificate_gets_no_link(
    tmp_path: Path, stranger: object
) -> None:
    assert callable(stranger)
    lab = make_lab(tmp_path / "lab")
    config_file = stranger(lab, tmp_path)
    with running_router(lab) as router:
        from contract.bus_files import load_zenoh_config_file  # noqa: PLC0415

        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(load_zenoh_config_file(config_file))
        router.wait_line(r"refused a TLS link")
        # the lab's own operator still gets in
        operator = lab.session("operator")
        operator.close()  # type: ignore[no-untyped-call]


def test_two_rigs_on_one_router_and_a_wildcard_estop_stops_both(tmp_path: Path) -> None:
    lab = make_lab(tmp_path / "lab", rigs=("bench-a", "bench-b"))
    with (
        running_router(lab),
        running_lab_server(lab, "bench-a"),
        running_lab_server(lab, "bench-b"),
    ):
        operator, observer = lab.session("operator"), lab.session("observer")
        try:
            for rig in ("bench-a", "bench-b"):
                _wait_for_server(operator, rig)
                (started,) = _ask(operator, RigKeys(rig).command, {"command": "start"})
                assert started["ok"] is True
            # each rig's server answers for its own rig only
            assert len(_ask(operator, RigKeys("bench-b").description)) == 1
            # a console (its bus client, from the operator's file) switches between them
            console = RigClient(
                "bench-a", (), "lab-console", zenoh_config_file=lab.client_file("operator")
            )
            try:
                wait_until(
                    lambda: console.status is not None and console.status.rig == "bench-a", 20.0
                )
                console.switch("bench-b")
                wait_until(
                    lambda: console.status is not None and console.status.rig == "bench-b", 20.0
                )
                assert console.params().ok  # an operator's file: its requests are answered
            finally:
                console.close()
            replies = _ask(observer, "biartic/*/estop")
            assert sorted(str(r["state"]) for r in replies) == ["estop", "estop"]
            for rig in ("bench-a", "bench-b"):
                assert _status(observer, rig).state == "estop"
        finally:
            operator.close()  # type: ignore[no-untyped-call]
            observer.close()  # type: ignore[no-untyped-call]
