"""The zenoh router: the meeting point services connect to.

One per host in a multi-host deployment (``router.connect`` links it to the other
hosts' routers). With ``router.tls_cert``/``tls_key`` it serves ``tls/`` and ``quic/``
endpoints, with ``router.users_file`` every session must authenticate by user/password,
and with ``router.acl`` only the roles granted may publish on their keys
(``shared.session.access_control``; see docs/deployment.md).
"""

from __future__ import annotations

from shared.config import RouterConfig
from shared.process import StopFlag, setup_logging
from shared.session import open_router


def describe(cfg: RouterConfig) -> str:
    parts = [f"listening on {', '.join(cfg.listen)}"]
    if cfg.connect:
        parts.append(f"linking to {', '.join(cfg.connect)}")
    if cfg.tls_cert:
        parts.append("TLS")
    if cfg.users_file:
        parts.append("user/password required")
    if cfg.acl:
        parts.append("access control: " + "; ".join(
            f"{'+'.join(g.roles)} for {', '.join(g.usernames + g.cert_common_names)}"
            for g in cfg.acl))
    return ", ".join(parts)


def serve(cfg: RouterConfig) -> None:
    log = setup_logging("router")
    stop = StopFlag()
    stop.install()
    session = open_router(cfg)
    log.info("routing (zid %s): %s", session.zid(), describe(cfg))
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
