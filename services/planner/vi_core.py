"""The planners a planner service can run, behind one small interface.

A core is handed models and the actor's current state and decides what to publish; the
service only moves messages. ``step`` is called in a loop and must return within about
``budget_s`` so the service stays responsive to new models and states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from shared.config import PlannerConfig, typed_options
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


# Value iteration's options (planner.options) and their types; all but max_states apply
# to a TEXPLORE forest only (R-Max explores through its own unknown pairs).
VI_OPTIONS: dict[str, type] = {"max_states": int, "exploration": str, "ee_visits": int,
                               "ee_reward": float, "ee_noop": float, "exact_k": float,
                               "ee_unsure": bool}
VI_EXPLORATION = ("greedy", "ee")


def parse_vi_options(raw: dict[str, Any]) -> dict[str, Any]:
    """planner.options for value iteration, checked, with the defaults filled in (those of
    UCT's options of the same names)."""
    out = typed_options(raw, VI_OPTIONS, "planner.options", "value_iteration")
    for key, ok, what in (("max_states", lambda v: v >= 1, "must be positive"),
                          ("ee_visits", lambda v: v >= 0, "must not be negative"),
                          ("exact_k", lambda v: v >= 0.0, "must not be negative"),
                          ("ee_noop", lambda v: 0.0 <= v <= 1.0, "must lie in [0, 1]")):
        if key in out and not ok(out[key]):
            raise ValueError(f"planner.options.{key}: {out[key]!r} {what}")
    kind = out.setdefault("exploration", "greedy")
    if kind not in VI_EXPLORATION:
        raise ValueError(f"planner.options.exploration: {kind!r} is not one of "
                         f"{', '.join(VI_EXPLORATION)} for value_iteration")
    out.setdefault("max_states", 20_000)
    out.setdefault("ee_visits", 1 if kind == "ee" else 0)
    out.setdefault("ee_noop", 0.5 if kind == "ee" else 0.0)
    out.setdefault("ee_reward", None)
    out.setdefault("exact_k", None)
    out.setdefault("ee_unsure", False)
    if out["ee_unsure"] and not out["ee_visits"]:
        raise ValueError('planner.options.ee_unsure: raises untried pairs, so it needs '
                         'exploration = "ee" (or ee_visits >= 1)')
    return out


def check_tabular_options(options: dict[str, Any]) -> None:
    """ValueError if parsed value-iteration ``options`` ask for a forest's exploration."""
    if options["exploration"] != "greedy" or options["ee_visits"] or (
            options["exact_k"] is not None):
        raise ValueError("planner.options exploration, ee_* and exact_k are for a TEXPLORE "
                         "forest; an R-Max model explores through its unknown pairs")


class ValueIterationCore:
    """Value iteration on the newest model, solved exactly: R-Max's tabular model (unknown
    pairs are worth qmax), or a TEXPLORE forest written out as a table over the discrete
    states it reaches (:mod:`services.planner.forest_table`)."""

    def __init__(self, spec: EnvSpec, cfg: PlannerConfig, budgeted: bool = False) -> None:
        from shared.snapshots.tabular import TabularModel

        self.spec = spec
        self.options = parse_vi_options(cfg.options)
        self.max_states = self.options["max_states"]
        self._forest = None  # the newest forest snapshot, when the learner is texplore
        self.clipped = 0  # forest successors beyond max_states at the last tabulation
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
        # Explicit exploration on a forest: pairs taken for real as the observations showed
        # them (state bytes -> per action count), so a pair the agent just tried stops being
        # optimistic before the model that holds it arrives; the table's counts take the
        # larger of these and the snapshot's (both count real experience: never too many).
        self._taken: dict[bytes, np.ndarray] = {}
        self._raw_table: Any = None  # the forest's table before the exploration adjustments
        self._seen = np.zeros((0, spec.num_actions))
        self._explore_dirty = False
        self.reexplored = 0  # re-solves because a pair was taken

    @property
    def updates(self) -> int:
        return self._updates

    def table_stats(self) -> dict[str, int]:
        stats = {"table_states": int(self.q.shape[0])}
        if self._forest is not None:
            stats["clipped_successors"] = self.clipped
            stats["reexplored"] = self.reexplored
        return stats

    def load_model(self, model: dict[str, Any]) -> None:
        from shared.snapshots.tabular import TabularModel

        if isinstance(model, dict) and "tree_root" in model:
            from services.planner.forest_table import check_tabulable
            from shared.snapshots.forest import ForestSnapshot

            snap = ForestSnapshot.from_dict(model)
            if snap.dim != self.spec.dim or snap.num_actions != self.spec.num_actions:
                raise ValueError(f"model is {snap.dim}-D with {snap.num_actions} actions; env "
                                 f"is {self.spec.dim}-D with {self.spec.num_actions}")
            check_tabulable(self.spec, snap.history)
            self._forest = snap
            self._dirty = True
            return
        check_tabular_options(self.options)
        new = TabularModel.from_dict(model)
        if new.dim != self.spec.dim or new.num_actions != self.spec.num_actions:
            raise ValueError(f"model is {new.dim}-D with {new.num_actions} actions; "
                             f"env is {self.spec.dim}-D with {self.spec.num_actions}")
        self.model = new
        self._dirty = True

    def q_values(self, state: np.ndarray) -> np.ndarray:
        """The last solve's action values of ``state`` (qmax for a state it did not list)."""
        return self._root_row(np.asarray(state, dtype=np.float64)).copy()

    def _root_row(self, root: np.ndarray) -> np.ndarray:
        idx = self.model.index_of(root)
        if idx is None or idx >= len(self.q):
            return np.full(self.spec.num_actions, self.qmax)
        return self.q[idx]

    def observe_pair(self, state: np.ndarray, action: int) -> None:
        """The agent took ``action`` in ``state`` (seen in the observations)."""
        if self._forest is None or self.options["ee_visits"] <= 0:
            return
        s = np.asarray(state, dtype=np.float64)
        counts = self._taken.setdefault((s + 0.0).tobytes(), np.zeros(self.spec.num_actions))
        counts[action] += 1
        row = self.model.index_of(s)
        if row is not None and row < len(self._seen) and \
                self._seen[row, action] < self.options["ee_visits"] <= counts[action]:
            self._explore_dirty = True

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float, history: tuple[int, ...] = ()) -> PolicyRows | None:
        from services.planner.value_iteration import solve

        if (self._forest is not None and root is not None
                and self.model.index_of(root) is None
                and self.model.num_states < self.max_states):
            self._dirty = True  # a root the table does not reach yet: list from it too
        retabulate = self._dirty
        if self._explore_dirty and not self._dirty and self._raw_table is not None:
            self._explore()  # the same states: the last values warm-start exactly
            self._dirty = True
            self.reexplored += 1
        self._explore_dirty = False
        if self._dirty:
            if self._forest is not None and retabulate:
                self._tabulate(root)
            # States are only ever appended (by the learner, or here as the seeds of the
            # next table), so old rows warm-start new ones.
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


    def _tabulate(self, root: np.ndarray | None) -> None:
        from services.planner.forest_table import tabulate

        snap = self._forest
        # The last table's states come first, in their order, so its values warm-start.
        parts = [self.model.states, snap.visit_states]
        if root is not None:
            parts.append(root[None, :])
        table = tabulate(snap, self.spec, np.vstack(parts), self.max_states)
        self._raw_table = table.model
        self._explore()
        self.clipped = table.clipped

    def _explore(self) -> None:
        from services.planner.forest_table import explore

        raw, o = self._raw_table, self.options
        taken = np.zeros((raw.num_states, self.spec.num_actions))
        for key, counts in self._taken.items():
            row = raw.index_of(np.frombuffer(key))
            if row is not None:
                taken[row] = counts
        ee_reward = self.spec.reward_max if o["ee_reward"] is None else o["ee_reward"]
        self.model, self._seen = explore(raw, self._forest, o["ee_visits"], ee_reward,
                                         o["ee_noop"], o["exact_k"], taken=taken,
                                         ee_unsure=o["ee_unsure"])


def make_core(spec: EnvSpec, cfg: PlannerConfig,
              budget_rollouts: int | None = None) -> PlannerCore:
    if cfg.algorithm == "value_iteration":
        return ValueIterationCore(spec, cfg, budgeted=budget_rollouts is not None)
    if cfg.algorithm == "uct":
        from services.planner.uct_core import UCTCore

        return UCTCore(spec, cfg, budget_rollouts)
    raise ValueError(f"planner.algorithm: unknown planner {cfg.algorithm!r}")
