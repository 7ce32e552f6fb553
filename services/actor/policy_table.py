"""The action values the actor holds: rows per state, merged from policy messages."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from shared.messages import Policy
from shared.snapshots.tabular import state_key


@dataclass(slots=True, frozen=True)
class Origin:
    """What every row of one policy message shares."""

    model_version: int
    policy_version: int
    experience_seq: int
    root_seq: int
    rollouts: int
    complete: bool
    received: float


@dataclass(slots=True, frozen=True)
class Row:
    q: np.ndarray
    origin: Origin

    # Flat accessors: callers ask a row, not its message.
    @property
    def model_version(self) -> int:
        return self.origin.model_version

    @property
    def policy_version(self) -> int:
        return self.origin.policy_version

    @property
    def experience_seq(self) -> int:
        return self.origin.experience_seq

    @property
    def root_seq(self) -> int:
        return self.origin.root_seq

    @property
    def rollouts(self) -> int:
        return self.origin.rollouts

    @property
    def complete(self) -> bool:
        return self.origin.complete

    @property
    def received(self) -> float:
        return self.origin.received


class PolicyTable:
    """Newest row per state. A ``full`` message replaces the table; others merge."""

    def __init__(self, max_rows: int = 1_000_000) -> None:
        self.rows: dict[bytes, Row] = {}
        self.max_rows = max_rows
        self.newest_version = -1
        self.received_at = 0.0

    def merge(self, msg: Policy) -> None:
        now = time.monotonic()
        origin = Origin(msg.model_version, msg.version, msg.experience_seq, msg.root_seq,
                        msg.rollouts, msg.complete, now)
        # One conversion per message, not per row: at 100 Hz the planner sends about as
        # many messages as the actor ticks, each with dozens of rows.
        fresh: dict[bytes, Row] = {}
        if len(msg.states):
            states = np.asarray(msg.states, dtype=np.float64).reshape(len(msg.states), -1)
            q = np.asarray(msg.q, dtype=np.float64)
            states = states + 0.0  # folds -0.0 into 0.0, as state_key does
            fresh = {s.tobytes(): Row(qs, origin) for s, qs in zip(states, q, strict=True)}
        if msg.full or len(self.rows) + len(fresh) > self.max_rows:
            self.rows = fresh  # one assignment: a reader sees the old or the new table
        else:
            self.rows.update(fresh)
        self.newest_version = max(self.newest_version, msg.version)
        self.received_at = now

    def lookup(self, state: np.ndarray | list[float]) -> Row | None:
        return self.rows.get(state_key(state))
