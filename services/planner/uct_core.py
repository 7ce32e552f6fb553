"""TEXPLORE's planner (UCT on the forest model) behind the planner service's interface.

Real time: plans from the actor's current state in slices and publishes that state's
action values after each, so the actor always holds values at most one slice old.
Budgeted: plans exactly K rollouts from each new (root, model) pair, publishes, and waits.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from services.planner.cores import PolicyRows
from shared.config import PlannerConfig
from shared.description import EnvSpec

OPTIONS: dict[str, type] = {"exploration": str, "epsilon": float, "variance": float,
                            "novelty": float, "lam": float, "max_depth": int,
                            "slice_s": float, "history": int, "neighbours": int,
                            "ee_visits": int, "ee_reward": float, "ee_uncertain": float,
                            "ee_terminal": bool, "ee_noop": float}
# "ee": explicit exploration (TEXPLORE-EE), see services/planner/uct.py's Exploration.
EXPLORATIONS = ("greedy", "epsilon", "vanir", "ee")


def parse_options(raw: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in OPTIONS:
            raise ValueError(f"planner.options.{key}: unknown option for uct "
                             f"(allowed: {', '.join(sorted(OPTIONS))})")
        if OPTIONS[key] is bool and isinstance(value, str):
            value = value.strip().lower() in {"1", "true", "yes", "on"}
        try:
            out[key] = OPTIONS[key](value)
        except (TypeError, ValueError):
            raise ValueError(f"planner.options.{key}: {value!r} is not a "
                             f"{OPTIONS[key].__name__}") from None
    if out.get("exploration", "greedy") not in EXPLORATIONS:
        raise ValueError(f"planner.options.exploration: {out['exploration']!r} is not one of "
                         f"{', '.join(EXPLORATIONS)}")
    return out


class UCTCore:
    def __init__(self, spec: EnvSpec, cfg: PlannerConfig, budget_rollouts: int | None = None
                 ) -> None:
        from services.planner.uct import Exploration, UCTPlanner

        opts = parse_options(cfg.options)
        kind = opts.get("exploration", "greedy")
        exploration = Exploration(
            epsilon=opts.get("epsilon", 0.1) if kind == "epsilon" else 0.0,
            variance=opts.get("variance", 1.0 if kind == "vanir" else 0.0),
            novelty=opts.get("novelty", 3.0 if kind == "vanir" else 0.0),
            ee_visits=opts.get("ee_visits", 1 if kind == "ee" else 0),
            ee_reward=opts.get("ee_reward"),
            ee_uncertain=opts.get("ee_uncertain", 0.0),
            ee_terminal=opts.get("ee_terminal", False),
            ee_noop=opts.get("ee_noop", 0.5 if kind == "ee" else 0.0),
        )
        self.spec = spec
        self.budget = budget_rollouts
        self.slice_s = opts.get("slice_s", 0.02)
        self.planner = UCTPlanner(spec, gamma=cfg.gamma, lam=opts.get("lam", 0.1),
                                  max_depth=opts.get("max_depth", 200), seed=cfg.seed,
                                  exploration=exploration, history=opts.get("history", 0))
        self._model_version = 0
        self._has_model = False
        self._done_here = 0
        self._updates = 0
        self._has_root = False
        # Successor rows are exact only when every feature is discrete (continuous
        # features are binned in the search tree, the actor looks up exact states).
        history = opts.get("history", 0)
        self.neighbours = (opts.get("neighbours", 32)
                           if all(f.discrete for f in spec.features) and not history else 0)

    @property
    def updates(self) -> int:
        return self._updates

    @property
    def busy(self) -> bool:
        """True while there is planning left to do (the service then does not wait)."""
        if not self._has_model or not self._has_root:
            return False
        return self.budget is None or self._done_here < self.budget

    def load_model(self, model: dict[str, Any]) -> None:
        from shared.snapshots.forest import ForestSnapshot

        snap = ForestSnapshot.from_dict(model)
        self._model_version += 1
        self.planner.set_model(snap, self._model_version)
        self._has_model = True

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float) -> PolicyRows | None:
        self._has_root = root is not None
        if root is None or not self._has_model:
            return None
        if root_changed or model_changed:
            self._done_here = 0  # count rollouts from this root with this model
        if self.budget is not None:
            if self._done_here >= self.budget:
                return None
            done = self.planner.plan(root, max_rollouts=self.budget - self._done_here)
        else:
            deadline = time.perf_counter() + min(budget_s, self.slice_s)
            done = self.planner.plan(root, deadline_s=deadline)
        self._done_here += done
        self._updates += done
        states, q = root[None, :].copy(), self.planner.q_values(root)[None, :]
        if self.neighbours and self.budget is None:
            # Real time: also the most-visited states of the search tree, which include
            # the root's likely successors, so the actor holds values for its next state
            # before the planner has seen it.
            extra_s, extra_q = self._most_visited(self.neighbours)
            states, q = np.vstack([states, extra_s]), np.vstack([q, extra_q])
        return PolicyRows(states, q, full=False, complete=False, rollouts=self._done_here)

    def _most_visited(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        n = self.planner.num_states
        visits = self.planner._ns[:n]  # noqa: SLF001 - read-only view of the search tree
        top = np.argsort(visits)[::-1][:k]
        dim = self.spec.dim
        return (self.planner._states[top, :dim].copy(),  # noqa: SLF001
                self.planner._q[top].copy())  # noqa: SLF001
