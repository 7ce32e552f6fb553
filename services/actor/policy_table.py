"""The action values the actor holds: rows per state, merged from policy messages."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from shared.messages import Policy
from shared.snapshots.tabular import state_key


@dataclass(slots=True)
class Row:
    q: np.ndarray
    model_version: int
    policy_version: int
    experience_seq: int
    root_seq: int
    rollouts: int
    complete: bool
    received: float


class PolicyTable:
    """Newest row per state. A ``full`` message replaces the table; others merge."""

    def __init__(self, max_rows: int = 1_000_000) -> None:
        self.rows: dict[bytes, Row] = {}
        self.max_rows = max_rows
        self.newest_version = -1
        self.received_at = 0.0

    def merge(self, msg: Policy) -> None:
        now = time.monotonic()
        fresh: dict[bytes, Row] = {}
        for state, q in zip(msg.states, msg.q, strict=True):
            fresh[state_key(state)] = Row(
                q=np.asarray(q, dtype=np.float64), model_version=msg.model_version,
                policy_version=msg.version, experience_seq=msg.experience_seq,
                root_seq=msg.root_seq, rollouts=msg.rollouts, complete=msg.complete,
                received=now,
            )
        if msg.full or len(self.rows) + len(fresh) > self.max_rows:
            self.rows = fresh  # one assignment: a reader sees the old or the new table
        else:
            self.rows.update(fresh)
        self.newest_version = max(self.newest_version, msg.version)
        self.received_at = now

    def lookup(self, state: np.ndarray | list[float]) -> Row | None:
        return self.rows.get(state_key(state))
