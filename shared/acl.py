"""The Zenoh access-control rules of the TLS example, derived from the authority table.

``shared/authority.py`` says which service rightfully publishes each key; this turns it into
the router's ``access_control`` section (deploy/zenoh/tls-acl/router.json5, where a test
checks the shipped file says exactly this). Each identity is a certificate common name:

* every service: observes everything (subscribes, liveliness, the admin space, service state),
  publishes only its own keys (the table, plus ``health/<svc>``, ``telemetry/<svc>/**`` and
  ``srv/<svc>/params/events``), declares only its own liveliness tokens (``alive/<svc>`` and
  ``alive/<svc>/<zid>``) and answers only its own queryables ``srv/<svc>/**``;
* ``monitor``: read-only: observes, queries ``srv/*/state``, publishes nothing (the tools' own
  tokens ``alive/monitor``, ``alive/operator`` and ``alive/evaluate`` aside: ``mobman evaluate``
  runs as monitor and the simulator waits for its token);
* ``operator``: observes and is the only identity that may set parameters
  (``srv/<service>/params``: a put, or a query carrying the new values).

Anything not allowed is refused (``default_permission: deny``).
"""

from __future__ import annotations

from shared import keys, processes
from shared.authority import RIGHTFUL, RIGHTFUL_PREFIXES

MONITOR = "monitor"
OPERATOR = "operator"
SERVICES = processes.SERVICES
IDENTITIES = (*SERVICES, MONITOR, OPERATOR)
EVALUATE = "evaluate"  # the run's listener (mobman evaluate, the compose stack's evaluator) runs as monitor
TOOLS = (MONITOR, OPERATOR, EVALUATE)  # the liveliness tokens the read-only identities may declare
ROBOT = "mobman/*"


def published_by(service: str) -> list[str]:
    """The key expressions ``service`` may put on (under mobman/<robot>/)."""
    own = [key for key, services in RIGHTFUL.items() if service in services]
    for prefix, services in RIGHTFUL_PREFIXES.items():
        if service in services and prefix in ("coord/", "truth/"):
            own.append(prefix + "**")
    if service == processes.SIM:
        own.append("sensor/**")
    if service == processes.PERCEPTION:
        own.append("perception/**")
    if service == processes.LOCALIZATION:
        own.append("state/**")
    own += [keys.health(service), f"telemetry/{service}/**", f"srv/{service}/params/events"]
    return sorted(set(own))


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def acl_config() -> dict:
    """The router's ``access_control`` section."""
    rules = [
        # both ways: the router also tells each client of the others' subscribers (so its publishers route)
        _rule("observe", ["ingress", "egress"], ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
              ["mobman/**", "@/**"]),
        _rule("query-state", ["ingress"], ["query"], [f"{ROBOT}/srv/*/state", "@/**"]),
        # the router hands every accepted sample, token, query and reply on to whom it concerns
        _rule("deliver", ["egress"], ["put", "delete", "liveliness_token", "query", "reply", "declare_queryable"],
              ["mobman/**", "@/**"]),
        _rule("set-params", ["ingress"], ["put", "query"], [f"{ROBOT}/srv/*/params"]),
        # the tools' own tokens; ``alive/evaluate`` is the listener's (mobman evaluate) that the simulator waits for
        _rule("monitor-token", ["ingress"], ["liveliness_token"], [f"{ROBOT}/alive/{t}{tail}" for t in TOOLS for tail in ("", "/**")]),
    ]
    subjects = [{"id": "robot", "cert_common_names": list(IDENTITIES)},
                {"id": OPERATOR, "cert_common_names": [OPERATOR]},
                {"id": MONITOR, "cert_common_names": [MONITOR, OPERATOR]}]
    policies = [{"id": "everyone observes", "rules": ["observe", "query-state", "deliver"], "subjects": ["robot"]},
                {"id": "the operator sets parameters", "rules": ["set-params"], "subjects": [OPERATOR]},
                {"id": "tools announce themselves", "rules": ["monitor-token"], "subjects": [MONITOR]}]
    for service in SERVICES:
        rules.append(_rule(f"publish-{service}", ["ingress"], ["put", "delete"],
                           [f"{ROBOT}/{k}" for k in published_by(service)]))
        rules.append(_rule(f"token-{service}", ["ingress"], ["liveliness_token"],
                           [f"{ROBOT}/alive/{service}", f"{ROBOT}/alive/{service}/*"]))
        rules.append(_rule(f"serve-{service}", ["ingress"], ["declare_queryable", "reply"], [f"{ROBOT}/srv/{service}/**"]))
        subjects.append({"id": service, "cert_common_names": [service]})
        policies.append({"id": f"{service} publishes its own keys",
                         "rules": [f"publish-{service}", f"token-{service}", f"serve-{service}"], "subjects": [service]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
