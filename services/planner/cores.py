"""The planners a planner service can run, behind one small interface.

A core is handed models and the actor's current state and decides what to publish; the
service only moves messages. ``step`` is called in a loop and must return within about
``budget_s`` so the service stays responsive to new models and states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from shared.config import PlannerConfig
from shared.description import EnvSpec


@dataclass
class PolicyRows:
    states: np.ndarray
    q: np.ndarray
    full: bool
    complete: bool
    rollouts: int


class PlannerCore(Protocol):
    def load_model(self, model: dict[str, Any]) -> None:
        """A new model snapshot (raises ValueError if it is malformed)."""

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float, history: tuple[int, ...] = ()) -> PolicyRows | None:
        """Plan for up to ``budget_s``; return rows to publish, or None. ``history``: the
        last actions before the root, most recent first (for a model with a history)."""

    @property
    def updates(self) -> int:
        """Planning updates done so far (solves, or rollouts)."""

    def table_stats(self) -> dict[str, int]:
        """Figures about the core's value table, for the service's metrics."""


class ValueIterationCore:
    """R-Max's planner: solve the tabular model; unknown pairs are worth qmax."""

    def __init__(self, spec: EnvSpec, cfg: PlannerConfig, budgeted: bool = False) -> None:
        from shared.snapshots.tabular import TabularModel

        self.spec = spec
        # A budgeted actor acts on a row only once it is planned on the newest experience.
        self.budgeted = budgeted
        # The learner's progress was announced with a single root row, so the last full
        # table's rows no longer say they are current.
        self._table_behind = False
        self.gamma = cfg.gamma
        self.tol = cfg.tolerance
        self.qmax = spec.qmax(cfg.gamma)
        self.model = TabularModel.empty(spec.dim, spec.num_actions)
        self.q = np.zeros((0, spec.num_actions))
        self._updates = 0
        self._dirty = True
        self.sweeps = 0

    @property
    def updates(self) -> int:
        return self._updates

    def table_stats(self) -> dict[str, int]:
        return {"table_states": int(self.q.shape[0])}

    def load_model(self, model: dict[str, Any]) -> None:
        from shared.snapshots.tabular import TabularModel

        new = TabularModel.from_dict(model)
        if new.dim != self.spec.dim or new.num_actions != self.spec.num_actions:
            raise ValueError(f"model is {new.dim}-D with {new.num_actions} actions; "
                             f"env is {self.spec.dim}-D with {self.spec.num_actions}")
        self.model = new
        self._dirty = True

    def _root_row(self, root: np.ndarray) -> np.ndarray:
        idx = self.model.index_of(root)
        if idx is None or idx >= len(self.q):
            return np.full(self.spec.num_actions, self.qmax)
        return self.q[idx]

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float, history: tuple[int, ...] = ()) -> PolicyRows | None:
        from services.planner.value_iteration import solve

        if self._dirty:
            # States are only ever appended by the learner, so old rows warm-start new ones.
            warm = self.q if len(self.q) <= self.model.num_states else None
            self.q, sweeps = solve(self.model, self.gamma, self.qmax, self.tol, q0=warm)
            self.sweeps += sweeps
            self._dirty = False
            self._updates += 1
            states, q = self.model.states, self.q
            if root is not None and self.model.index_of(root) is None:
                states = np.vstack([states, root[None, :]])
                q = np.vstack([q, self._root_row(root)[None, :]])
            self._table_behind = False
            return PolicyRows(states.copy(), q.copy(), full=True, complete=True, rollouts=1)
        # A new root the model knows already has its row in the last full table; only an
        # unknown one needs a row of its own (at 100 Hz, one message per step otherwise).
        # Learner progress does need one: it tells a budgeted actor the values are current,
        # and so does a new root once that progress reached only an earlier root (the
        # progress can overtake the observation that made the experience).
        if model_changed:
            self._table_behind = True
        if root is None:
            return None
        if model_changed or (root_changed and (
                self.model.index_of(root) is None or (self.budgeted and self._table_behind))):
            return PolicyRows(root[None, :].copy(), self._root_row(root)[None, :].copy(),
                              full=False, complete=True, rollouts=1)
        return None


def make_core(spec: EnvSpec, cfg: PlannerConfig,
              budget_rollouts: int | None = None) -> PlannerCore:
    if cfg.algorithm == "value_iteration":
        return ValueIterationCore(spec, cfg, budgeted=budget_rollouts is not None)
    if cfg.algorithm == "uct":
        from services.planner.uct_core import UCTCore

        return UCTCore(spec, cfg, budget_rollouts)
    raise ValueError(f"planner.algorithm: unknown planner {cfg.algorithm!r}")
