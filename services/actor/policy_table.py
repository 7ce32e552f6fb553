"""The action values the actor holds: rows per state, merged from policy messages."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from shared.grid import Grid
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
    root_env: str = ""
    # Highest experience learned by actor (a fleet's); empty: experience_seq says it.
    experience_seqs: dict[str, int] = field(default_factory=dict)
    planner_id: str = ""

    def learned_from(self, actor_id: str) -> int:
        """The highest of ``actor_id``'s experiences the values were planned on."""
        if self.experience_seqs:
            return self.experience_seqs.get(actor_id, -1)
        return self.experience_seq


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
    def root_env(self) -> str:
        return self.origin.root_env

    @property
    def complete(self) -> bool:
        return self.origin.complete

    @property
    def received(self) -> float:
        return self.origin.received


@dataclass(slots=True, frozen=True)
class GridValues:
    """A grid policy: action values per node, interpolated at the state looked up."""

    grid: Grid
    q: np.ndarray
    origin: Origin

    def row(self, state: np.ndarray | list[float]) -> Row | None:
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (self.grid.dim,) or not np.all(np.isfinite(x)):
            return None
        return Row(self.grid.interpolate(self.q, x)[0], self.origin)


class PolicyTable:
    """Newest row per state. A ``full`` message replaces the table; others merge.

    A grid policy (a message with ``grid``) answers every state its rows do not: its values
    interpolated at the state. A newer grid replaces an older one.

    A late joiner asks the planners for their newest messages (``backfill``). The replies
    travel another path than the live messages, so one can arrive after a newer live
    message of the same planner; such a stale reply only fills states the table lacks and
    never replaces newer rows or the whole table. Live messages always merge: a restarted
    planner counts its versions from 1 again.

    Several planners searching from the same root (root-parallel): once a second planner
    is heard, a state's rows from the planners' searches of one root (the same env and
    seq) are combined, the action values averaged with the planners' rollouts as weights
    and the rollouts added, so K rollouts split across P planners count as K. Each
    planner's newest row replaces its own earlier one; a newer root's replaces them all.
    """

    def __init__(self, max_rows: int = 1_000_000) -> None:
        self.rows: dict[bytes, Row] = {}
        self.max_rows = max_rows
        self.newest_version = -1
        self.received_at = 0.0
        self._newest_live: dict[str, int] = {}  # per planner
        self._heard_at: dict[str, float] = {}  # per planner: its last live message
        self.stale_replies = 0
        self.grid: GridValues | None = None
        # Per state, each planner's newest row from the newest root searched (once two
        # planners are heard).
        self.parts: dict[bytes, dict[str, Row]] = {}
        self.combined_rows = 0  # rows that combined two or more planners' searches
        self._merging = threading.Lock()  # a backfill and a live message may merge at once

    def merge(self, msg: Policy, backfill: bool = False) -> None:
        with self._merging:
            self._merge(msg, backfill)

    def _merge(self, msg: Policy, backfill: bool) -> None:
        now = time.monotonic()
        stale = backfill and msg.version <= self._newest_live.get(msg.planner_id, -1)
        origin = Origin(msg.model_version, msg.version, msg.experience_seq, msg.root_seq,
                        msg.rollouts, msg.complete, now, msg.root_env,
                        dict(msg.experience_seqs), msg.planner_id)
        # One conversion per message, not per row: at 100 Hz the planner sends about as
        # many messages as the actor ticks, each with dozens of rows.
        if msg.grid is not None:
            self._merge_grid(msg, origin, stale, backfill, now)
            return
        fresh: dict[bytes, Row] = {}
        if len(msg.states):
            states = np.asarray(msg.states, dtype=np.float64).reshape(len(msg.states), -1)
            q = np.asarray(msg.q, dtype=np.float64)
            states = states + 0.0  # folds -0.0 into 0.0, as state_key does
            fresh = {s.tobytes(): Row(qs, origin) for s, qs in zip(states, q, strict=True)}
        if stale:
            self.stale_replies += 1
            fresh.update(self.rows)  # every row the table holds is newer than the reply's
            if len(fresh) <= self.max_rows:
                self.rows = fresh
            return
        if not backfill:
            self._newest_live[msg.planner_id] = msg.version
            self._heard_at[msg.planner_id] = now
        if msg.full or len(self.rows) + len(fresh) > self.max_rows:
            self.parts = {}
            self.rows = fresh  # one assignment: a reader sees the old or the new table
        else:
            if len(self._newest_live) > 1 and origin.root_seq >= 0 and not origin.complete:
                fresh = {key: self._combined(key, row) for key, row in fresh.items()}
            self.rows.update(fresh)
        self.newest_version = max(self.newest_version, msg.version)
        self.received_at = now

    def _combined(self, key: bytes, row: Row) -> Row:
        """``row`` combined with the other planners' rows of the same state from a search
        of the same root (see the class notes)."""
        if len(self.parts) >= self.max_rows:
            self.parts = {}
        mine = row.origin
        root = (mine.root_env, mine.root_seq)
        parts = self.parts.get(key)
        if parts is None:  # rows from before a second planner was heard, or full tables
            old = self.rows.get(key)
            parts = {old.origin.planner_id: old} if old is not None else {}
        newest = max((r.origin.root_seq for r in parts.values()
                      if r.origin.root_env == mine.root_env), default=-1)
        if newest > mine.root_seq and key in self.rows:
            return self.rows[key]  # a late row of an older search of this env's
        same = {p: r for p, r in parts.items()
                if (r.origin.root_env, r.origin.root_seq) == root}
        same[mine.planner_id] = row
        self.parts[key] = same
        if len(same) == 1:
            return row
        self.combined_rows += 1
        weights = np.array([max(r.rollouts, 1) for r in same.values()], dtype=np.float64)
        q = np.average(np.stack([r.q for r in same.values()]), axis=0, weights=weights)
        return Row(q, replace(mine, rollouts=sum(r.rollouts for r in same.values()),
                              model_version=max(r.model_version for r in same.values())))

    def _merge_grid(self, msg: Policy, origin: Origin, stale: bool, backfill: bool,
                    now: float) -> None:
        if stale:
            self.stale_replies += 1
            if self.grid is None:  # better than no values at all
                self.grid = GridValues(Grid.from_dict(msg.grid or {}), msg.q, origin)
            return
        if not backfill:
            self._newest_live[msg.planner_id] = msg.version
            self._heard_at[msg.planner_id] = now
        grid = GridValues(Grid.from_dict(msg.grid or {}), np.asarray(msg.q, dtype=np.float64),
                          origin)
        if self.grid is None:
            # The first interpolation compiles (or loads) the grid's kernels: hundreds of
            # milliseconds, which belong here, before control starts, not in a tick.
            grid.row(grid.grid.lows)
        if msg.full:
            self.rows = {}  # rows of an older solve would shadow the new values
        self.grid = grid
        self.newest_version = max(self.newest_version, msg.version)
        self.received_at = now

    def root_parts(self, state: np.ndarray | list[float]) -> set[str]:
        """The planners whose searches of one root a state's row combines (root-parallel),
        or the one planner the row came from."""
        key = state_key(state)
        row = self.rows.get(key)
        if row is None:
            return set()
        root = (row.origin.root_env, row.origin.root_seq)
        parts = self.parts.get(key) or {row.origin.planner_id: row}
        return {p for p, r in parts.items() if (r.origin.root_env, r.origin.root_seq) == root}

    def planners(self) -> set[str]:
        """Every planner heard live."""
        return set(self._heard_at)

    def silent(self, planners: set[str], for_s: float, now: float | None = None) -> bool:
        """Whether none of ``planners`` was heard live within the last ``for_s``."""
        now = time.monotonic() if now is None else now
        return all(now - self._heard_at.get(p, -float("inf")) > for_s for p in planners)

    @property
    def empty(self) -> bool:
        """No values for any state yet (no rows and no grid)."""
        return not self.rows and self.grid is None

    def lookup(self, state: np.ndarray | list[float]) -> Row | None:
        row = self.rows.get(state_key(state))
        if row is None and self.grid is not None:
            return self.grid.row(state)
        return row
