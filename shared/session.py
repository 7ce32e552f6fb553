"""zenoh session set-up: explicit endpoints, multicast scouting always off."""

from __future__ import annotations

import json
from typing import Any

import zenoh

from shared.config import BusConfig, ConfigError


def _base(mode: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def _apply_security(conf: zenoh.Config, bus: BusConfig) -> None:
    tls: dict[str, Any] = {}
    if bus.tls_root_ca:
        tls["root_ca_certificate"] = bus.tls_root_ca
    if bus.tls_cert and bus.tls_key:
        tls["connect_certificate"] = bus.tls_cert
        tls["connect_private_key"] = bus.tls_key
        tls["enable_mtls"] = True
    if tls:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    if bus.user is not None:
        auth = {"user": bus.user, "password": bus.password or ""}
        conf.insert_json5("transport/auth/usrpwd", json.dumps(auth))


def client_config(bus: BusConfig) -> zenoh.Config:
    conf = _base(bus.mode)
    if bus.connect:
        conf.insert_json5("connect/endpoints", json.dumps(bus.connect))
        # Keep trying for a while at start (the router may come up a moment later).
        conf.insert_json5("connect/timeout_ms", str(int(bus.connect_timeout_s * 1000)))
    if bus.listen:
        conf.insert_json5("listen/endpoints", json.dumps(bus.listen))
    _apply_security(conf, bus)
    return conf


def open_session(bus: BusConfig) -> zenoh.Session:
    """Open a session or fail with a message naming the endpoints."""
    try:
        return zenoh.open(client_config(bus))
    except zenoh.ZError as exc:
        raise ConfigError(
            f"bus.connect: cannot reach {', '.join(bus.connect) or '(none)'} within "
            f"{bus.connect_timeout_s:g} s ({exc}); is the router running?"
        ) from None


def router_config(listen: list[str], extra_json5: dict[str, Any] | None = None) -> zenoh.Config:
    conf = _base("router")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    for key, value in (extra_json5 or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def open_router(listen: list[str], extra_json5: dict[str, Any] | None = None) -> zenoh.Session:
    try:
        return zenoh.open(router_config(listen, extra_json5))
    except zenoh.ZError as exc:
        raise ConfigError(f"router.listen: cannot listen on {listen} ({exc})") from None
