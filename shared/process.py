"""What every process of a run shares, the router included: logging and stop signals.

Apart from :mod:`shared.service` (the bus, messages, the env's description) so that the
router, which needs only zenoh, loads none of that (numpy, the message models).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading


def setup_logging(name: str, level: int = logging.INFO) -> logging.Logger:
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
    )
    return logging.getLogger(f"rtmba.{name}")


class StopFlag:
    """Set by SIGINT/SIGTERM; services poll it or wait on it."""

    def __init__(self) -> None:
        self.event = threading.Event()

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def is_set(self) -> bool:
        return self.event.is_set()

    def wait(self, timeout: float) -> bool:
        return self.event.wait(timeout)
