"""Grid value iteration as a planner core (GP-RMAX's planner): a model written out on a
grid (:mod:`shared.snapshots.grid_model`) solved by :mod:`services.planner.grid_vi`, its
action values published per node so the actor interpolates them at any state."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from services.planner.grid_vi import GridBackup
from services.planner.interface import PolicyRows
from shared.config import PlannerConfig
from shared.description import EnvSpec
from shared.options import option
from shared.snapshots.grid_model import GridModel


@dataclass(frozen=True)
class GridVIOptions:
    """Grid value iteration (planner.options)."""

    max_sweeps: int = option(2_000, "sweeps per model at most (a budgeted solve stops there)",
                             ge=1)
    hold: int = option(64, "the most steps a node's backup holds its action, following the "
                           "model until the state has crossed one node spacing (1: the "
                           "one-step backup)", ge=1)


class GridVICore:
    """Solves each new grid model from the last values (warm start); publishes the whole
    node table once converged (or, in real time, whenever a budget's sweeps moved it)."""

    name = "gridvi"
    accepts: ClassVar[tuple[str, ...]] = ("grid",)
    Options: ClassVar[type] = GridVIOptions

    def __init__(self, spec: EnvSpec, cfg: PlannerConfig, options: GridVIOptions,
                 budget_rollouts: int | None = None) -> None:
        self.spec = spec
        self.options = options
        self.budgeted = budget_rollouts is not None
        self.gamma = cfg.gamma
        self.tol = cfg.tolerance
        self.v_max = spec.qmax(cfg.gamma)
        self.model: GridModel | None = None
        self.backup: GridBackup | None = None
        self.q = np.zeros((0, spec.num_actions))
        self._updates = 0
        self.sweeps = 0
        self._sweeps_this_model = 0
        self._solved = False  # the current model's values converged (or hit max_sweeps)
        self._published = True
        self._table_behind = False
        self.last_solve_s = 0.0

    @property
    def has_model(self) -> bool:
        return self.model is not None

    @property
    def updates(self) -> int:
        return self._updates

    def table_stats(self) -> dict[str, int]:
        return {"grid_nodes": 0 if self.model is None else self.model.grid.size,
                "sweeps": self.sweeps}

    def load_model(self, model: dict[str, Any]) -> None:
        new = GridModel.from_dict(model)
        if new.grid.dim != self.spec.dim or new.num_actions != self.spec.num_actions:
            raise ValueError(f"model is {new.grid.dim}-D with {new.num_actions} actions; env "
                             f"is {self.spec.dim}-D with {self.spec.num_actions}")
        same_grid = self.model is not None and self.model.grid == new.grid
        self.model = new
        self.backup = GridBackup(new.grid, new.next_states, new.reward, new.terminal,
                                 new.uncertainty, self.gamma, self.v_max, self.options.hold)
        if not same_grid:
            self.q = self.backup.initial()
        self._solved = False
        self._sweeps_this_model = 0

    def q_values(self, state: np.ndarray) -> np.ndarray:
        """The newest values interpolated at ``state`` (V_MAX before any model)."""
        if self.model is None:
            return np.full(self.spec.num_actions, self.v_max)
        return self.model.grid.interpolate(self.q, np.asarray(state, dtype=np.float64))[0]

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float, history: tuple[int, ...] = ()) -> PolicyRows | None:
        if self.backup is None or self.model is None:
            return None
        if not self._solved:
            started = time.perf_counter()
            # Budgeted: solve to the tolerance (one solve per action). Real time: sweep in
            # slices until the budget is spent, then publish what the sweeps reached.
            left = self.options.max_sweeps - self._sweeps_this_model
            while left > 0:
                chunk = left if self.budgeted else min(left, 10)
                made, residual = self.backup.sweep(self.q, tol=self.tol, max_sweeps=chunk)
                self.sweeps += made
                self._sweeps_this_model += made
                left -= made
                if residual < self.tol:
                    break
                if not self.budgeted and time.perf_counter() - started >= budget_s:
                    break
            self._solved = left <= 0 or residual < self.tol
            self.last_solve_s = time.perf_counter() - started
            self._updates += 1
            self._table_behind = False
            return PolicyRows(np.zeros((0, self.spec.dim)), self.q.copy(), full=True,
                              complete=self._solved, rollouts=1,
                              grid=self.model.grid.to_dict())
        # The learner's progress without a new model: a row at the root says the values
        # are current, for a budgeted actor (as value iteration does).
        if model_changed:
            self._table_behind = True
        if root is None:
            return None
        if model_changed or (root_changed and self.budgeted and self._table_behind):
            return PolicyRows(root[None, :].copy(), self.q_values(root)[None, :].copy(),
                              full=False, complete=True, rollouts=1)
        return None
