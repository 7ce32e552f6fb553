"""Experiences to the learner in as few bus messages as the latency allows.

Every bus message costs the actor about a tenth of a millisecond of CPU whatever its size
(zenoh's threads wake, the GIL changes hands), so at 100 Hz one message per experience
is a large share of the actor's budget. The sender is a rate limiter, not a delay: an
experience goes out at once if the last message left at least ``min_interval_s`` ago
(always so at 10 Hz), otherwise it waits for the tick thread's next ``poll`` after that
interval, together with any others that arrived meanwhile.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

Record = dict[str, Any]


class ExperienceSender:
    def __init__(self, publish: Callable[[list[Record]], None], min_interval_s: float,
                 max_batch: int = 256) -> None:
        self.publish = publish
        self.min_interval_s = max(0.0, min_interval_s)
        self.max_batch = max(1, max_batch)
        self._pending: list[Record] = []
        self._last_sent = -float("inf")
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()  # keeps messages in sequence order

    def add(self, record: Record) -> None:
        with self._lock:
            self._pending.append(record)
        self._send_if_due()

    def poll(self) -> None:
        """Send what waited long enough; the tick thread calls this after each action."""
        if self._pending:
            self._send_if_due()

    def flush(self) -> None:
        """Send everything now (at shutdown)."""
        self._send_if_due(force=True)

    def _send_if_due(self, force: bool = False) -> None:
        with self._send_lock:
            with self._lock:
                now = time.monotonic()
                due = (force or now - self._last_sent >= self.min_interval_s
                       or len(self._pending) >= self.max_batch)
                if not due or not self._pending:
                    return
                batch, self._pending = self._pending, []
                self._last_sent = now
            self.publish(batch)

    @property
    def pending(self) -> int:
        return len(self._pending)
