"""zenoh session set-up: explicit endpoints, multicast scouting and shared memory always off.

TLS and user/password settings map onto zenoh 1.10's configuration keys
(``transport/link/tls/*``, ``transport/auth/usrpwd/*``; checked against the schema
``zenoh.Config().get_json("transport")`` prints). TLS settings apply to ``tls/`` and
``quic/`` endpoints alike.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import zenoh

from shared.config import AclGrant, BusConfig, ConfigError, RouterConfig


def _base(mode: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Shared memory off: each session's 16 MiB pool becomes resident as payloads over 3 KiB
    # cycle through it, in its owner and again in the router, which maps every client's
    # (80 MB of a five-process run); a snapshot over loopback TCP costs a copy instead.
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def _insert(conf: zenoh.Config, key: str, value: Any) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config {key} = {value!r}: {exc}") from None


def _existing(what: str, path: str) -> str:
    if not Path(path).is_file():
        raise ConfigError(f"{what}: {path} does not exist")
    return str(Path(path).resolve())


def read_password(password: str | None, password_file: str | None, what: str) -> str | None:
    if password_file is None:
        return password
    try:
        lines = Path(password_file).read_text().splitlines()
    except OSError as exc:
        raise ConfigError(f"{what}.password_file: cannot read {password_file} ({exc})") from None
    if not lines or not lines[0]:
        raise ConfigError(f"{what}.password_file: {password_file} is empty")
    return lines[0]


def _apply_security(conf: zenoh.Config, bus: BusConfig) -> None:
    tls: dict[str, Any] = {}
    if bus.tls_root_ca:
        tls["root_ca_certificate"] = _existing("bus.tls_root_ca", bus.tls_root_ca)
    if bus.tls_cert and bus.tls_key:
        tls["connect_certificate"] = _existing("bus.tls_cert", bus.tls_cert)
        tls["connect_private_key"] = _existing("bus.tls_key", bus.tls_key)
        tls["enable_mtls"] = True
    if tls:
        _insert(conf, "transport/link/tls", tls)
    if bus.user is not None:
        password = read_password(bus.password, bus.password_file, "bus") or ""
        _insert(conf, "transport/auth/usrpwd", {"user": bus.user, "password": password})


def client_config(bus: BusConfig) -> zenoh.Config:
    conf = _base(bus.mode)
    if bus.connect:
        _insert(conf, "connect/endpoints", bus.connect)
        # Keep trying for a while at start (the router may come up a moment later).
        conf.insert_json5("connect/timeout_ms", str(int(bus.connect_timeout_s * 1000)))
    if bus.listen:
        _insert(conf, "listen/endpoints", bus.listen)
    _apply_security(conf, bus)
    return conf


def open_session(bus: BusConfig) -> zenoh.Session:
    """Open a session or fail with a message naming the endpoints."""
    conf = client_config(bus)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        hint = "is the router running?"
        if bus.user is not None or bus.tls_root_ca:
            hint += " are the credentials and certificates the router expects?"
        raise ConfigError(
            f"bus.connect: cannot reach {', '.join(bus.connect) or '(none)'} within "
            f"{bus.connect_timeout_s:g} s ({exc}); {hint}"
        ) from None


# -- access control --------------------------------------------------------------------
#
# What each role may send into a router (ingress), by key expression of every run
# (rtmba/*/...). Everything else a session sends is denied: a put, a queryable, a reply
# or a liveliness token on another role's keys never goes further than the router.
# Every authenticated role may subscribe and query anything under rtmba/**, and the
# router delivers (egress) anything under rtmba/** to it.

_READ = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
_ALL = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
        "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]

ROLE_PUTS: dict[str, list[str]] = {
    "env": ["rtmba/*/env/*/observation", "rtmba/*/env/*/description"],
    "actor": ["rtmba/*/env/*/action", "rtmba/*/experience/*"],
    "learner": ["rtmba/*/model/*"],
    "planner": ["rtmba/*/policy/*"],
    "observer": [],
}
ROLE_QUERYABLES: dict[str, list[str]] = {
    "env": ["rtmba/*/env/*/description", "rtmba/*/env/*/seeds"],
    "actor": ["rtmba/*/experience_log/*"],
    "learner": ["rtmba/*/model/*"],
    "planner": ["rtmba/*/policy/*"],
    "observer": [],
}


def _role_rules(role: str) -> list[dict[str, Any]]:
    own = [f"rtmba/*/metrics/{role}/*"] if role != "observer" else []
    rules = []
    puts = ROLE_PUTS[role] + own
    if puts:
        rules.append({"id": f"{role}-put", "messages": ["put"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": puts})
    if ROLE_QUERYABLES[role]:
        rules.append({"id": f"{role}-serve", "messages": ["declare_queryable", "reply"],
                      "flows": ["ingress"], "permission": "allow",
                      "key_exprs": ROLE_QUERYABLES[role]})
    if role != "observer":
        rules.append({"id": f"{role}-token", "messages": ["liveliness_token"],
                      "flows": ["ingress"], "permission": "allow",
                      "key_exprs": [f"rtmba/*/health/{role}/*"]})
    return rules


def access_control(grants: list[AclGrant]) -> dict[str, Any]:
    """zenoh 1.10 ``access_control`` (rules, subjects, policies) for role grants."""
    rules: list[dict[str, Any]] = [
        {"id": "read", "messages": _READ, "flows": ["ingress"], "permission": "allow",
         "key_exprs": ["rtmba/**"]},
        {"id": "deliver", "messages": _ALL, "flows": ["egress"], "permission": "allow",
         "key_exprs": ["rtmba/**"]},
    ]
    for role in ROLE_PUTS:
        rules += _role_rules(role)
    subjects, policies = [], []
    for i, grant in enumerate(grants):
        subject: dict[str, Any] = {"id": f"grant{i}"}
        if grant.usernames:
            subject["usernames"] = grant.usernames
        if grant.cert_common_names:
            subject["cert_common_names"] = grant.cert_common_names
        subjects.append(subject)
        ids = ["read", "deliver"] + [r["id"] for role in grant.roles for r in _role_rules(role)]
        policies.append({"id": f"policy{i}", "rules": ids, "subjects": [subject["id"]]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(cfg: RouterConfig | list[str],
                  extra_json5: dict[str, Any] | None = None) -> zenoh.Config:
    """A router's zenoh configuration (a bare endpoint list is accepted for old callers)."""
    if isinstance(cfg, list):
        cfg = RouterConfig(listen=cfg)
    conf = _base("router")
    _insert(conf, "listen/endpoints", cfg.listen)
    if cfg.connect:
        _insert(conf, "connect/endpoints", cfg.connect)
    tls: dict[str, Any] = {}
    if cfg.tls_cert and cfg.tls_key:
        tls["listen_certificate"] = _existing("router.tls_cert", cfg.tls_cert)
        tls["listen_private_key"] = _existing("router.tls_key", cfg.tls_key)
    if cfg.tls_root_ca:
        tls["root_ca_certificate"] = _existing("router.tls_root_ca", cfg.tls_root_ca)
    if tls:
        _insert(conf, "transport/link/tls", tls)
    usrpwd: dict[str, Any] = {}
    if cfg.users_file:
        usrpwd["dictionary_file"] = _existing("router.users_file", cfg.users_file)
    if cfg.user is not None:
        usrpwd["user"] = cfg.user
        usrpwd["password"] = read_password(cfg.password, cfg.password_file, "router") or ""
    if usrpwd:
        _insert(conf, "transport/auth/usrpwd", usrpwd)
    if cfg.acl:
        _insert(conf, "access_control", access_control(cfg.acl))
    for key, value in {**cfg.zenoh, **(extra_json5 or {})}.items():
        _insert(conf, key, value)
    return conf


def open_router(cfg: RouterConfig | list[str],
                extra_json5: dict[str, Any] | None = None) -> zenoh.Session:
    conf = router_config(cfg, extra_json5)
    listen = cfg if isinstance(cfg, list) else cfg.listen
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ConfigError(f"router.listen: cannot listen on {listen} ({exc})") from None
