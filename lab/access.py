"""The router's access control, from the lab's roles: who may do what on the bus.

Zenoh's access control filters messages on each link of the router by the certificate
common name of the other end (TLS with client certificates: no certificate, no link).
Everything not allowed here is denied:

- a rig's server (`[access.rigs]`, rig name -> common name) may publish, answer and
  hold its liveliness token on its own rig's keys, and subscribe to every rig's;
- an operator may subscribe to everything, query every rig (`command`, `params`, the
  recorder, a replay), send heartbeats (the deadman counts operator consoles) and run a
  recorder elsewhere (the `recorder` queryable and its status);
- an observer may subscribe to everything and query only `description`, `design` and
  `estop`: E-STOP is open to every authenticated client.

Egress is open on biartic/**: whatever reached the router may reach anyone
authenticated. A denied message is dropped without an answer: clients say "refused" when
a live server does not answer (console/rig_client.py), and the router reports each denial
as a security event (lab/refusals.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from contract.bus import check_rig_name

_SEE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EVERY_MESSAGE = [
    "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]  # fmt: skip
OBSERVER_QUERIES = ("description", "design", "estop")
OPERATOR_PUTS = ("heartbeat/*", "recorder/status", "security")


@dataclass(frozen=True, slots=True)
class Roles:
    """Certificate common names by role."""

    rigs: dict[str, str]
    """Rig name -> the common name of its server's certificate."""
    operators: tuple[str, ...]
    observers: tuple[str, ...]

    def __post_init__(self) -> None:
        for rig in self.rigs:
            check_rig_name(rig)
        names = [*self.rigs.values(), *self.operators, *self.observers]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"common names {twice} have more than one role; give each one role")
        if not all(names):
            raise ValueError("a role names an empty common name")

    def role_of(self, common_name: str) -> str:
        if common_name in self.rigs.values():
            return "rig"
        if common_name in self.operators:
            return "operator"
        if common_name in self.observers:
            return "observer"
        return "unknown"


def _rule(
    rule_id: str, messages: list[str], keys: list[str], flow: str = "ingress"
) -> dict[str, object]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    }


def access_control_json(roles: Roles) -> dict[str, object]:
    """The `access_control` section of the router's Zenoh configuration."""
    rules = [
        _rule("receive", _EVERY_MESSAGE, ["biartic/**"], flow="egress"),
        _rule("see", _SEE, ["biartic/**"]),
        _rule("observer-query", ["query"], [f"biartic/*/{leaf}" for leaf in OBSERVER_QUERIES]),
        _rule("operator-query", ["query"], ["biartic/**"]),
        _rule("operator-put", ["put", "delete"], [f"biartic/*/{leaf}" for leaf in OPERATOR_PUTS]),
        _rule("operator-recorder", ["declare_queryable", "reply"], ["biartic/*/recorder"]),
    ]
    subjects: list[dict[str, object]] = []
    policies: list[dict[str, object]] = []
    for rig, common_name in sorted(roles.rigs.items()):
        rules.append(_rule(f"rig-{rig}", _EVERY_MESSAGE, [f"biartic/{rig}/**"]))
        subjects.append({"id": f"rig-{rig}", "cert_common_names": [common_name]})
        policies.append({"rules": ["receive", "see", f"rig-{rig}"], "subjects": [f"rig-{rig}"]})
    if roles.operators:
        subjects.append({"id": "operators", "cert_common_names": list(roles.operators)})
        policies.append({
            "rules": ["receive", "see", "operator-query", "operator-put", "operator-recorder"],
            "subjects": ["operators"],
        })  # fmt: skip
    if roles.observers:
        subjects.append({"id": "observers", "cert_common_names": list(roles.observers)})
        policies.append({"rules": ["receive", "see", "observer-query"], "subjects": ["observers"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
