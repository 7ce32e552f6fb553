"""The zenoh router: the meeting point services connect to."""

from __future__ import annotations

from shared.config import RouterConfig
from shared.service import StopFlag, setup_logging
from shared.session import open_router


def serve(cfg: RouterConfig) -> None:
    log = setup_logging("router")
    stop = StopFlag()
    stop.install()
    session = open_router(cfg.listen)
    log.info("routing on %s (zid %s)", ", ".join(cfg.listen), session.zid())
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
