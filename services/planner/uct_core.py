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
from shared.config import PlannerConfig, typed_options
from shared.description import EnvSpec

OPTIONS: dict[str, type] = {"exploration": str, "epsilon": float, "variance": float,
                            "novelty": float, "lam": float, "max_depth": int,
                            "slice_s": float, "history": int, "neighbours": int,
                            "ee_visits": int, "ee_reward": float, "ee_uncertain": float,
                            "ee_terminal": bool, "ee_noop": float, "ee_known": bool,
                            "vanir_known": bool, "publish_s": float, "max_states": int,
                            "exact_k": float, "vanir_scale": str, "exact_stays": bool,
                            "coupled": bool}
# "ee": explicit exploration (TEXPLORE-EE), see services/planner/uct.py's Exploration.
EXPLORATIONS = ("greedy", "epsilon", "vanir", "ee")
# nstates: bins per continuous feature for the value table, a number or one per feature
# (a list, or a comma-separated string); discrete features always round. Default 10, and
# the thesis's car bins on the car velocity task.
DEFAULT_NSTATES: dict[str, list[int]] = {"carvel": [12, 48, 4, 10]}


def _nstates(value: Any) -> int | list[int]:
    if isinstance(value, str):
        parts = [p for p in value.replace("[", "").replace("]", "").split(",") if p.strip()]
        value = [int(p) for p in parts] if len(parts) > 1 else int(parts[0])
    if isinstance(value, list | tuple):
        return [int(v) for v in value]
    if isinstance(value, bool) or not float(value).is_integer():
        raise ValueError(value)
    return int(value)


_nstates.__name__ = "number or list of numbers"
OPTIONS["nstates"] = _nstates


def check_history(learner_options: dict[str, Any], planner_options: dict[str, Any]) -> None:
    """ValueError unless ``learner.options.history`` and ``planner.options.history`` agree
    (both default to 0): the model's inputs and the planner's states must carry the same
    last k actions."""
    lh = int(learner_options.get("history", 0))
    ph = int(planner_options.get("history", 0))
    if lh != ph:
        raise ValueError(f"learner.options.history ({lh}) and planner.options.history ({ph}) "
                         "must be equal: the model's input and the planner's state both hold "
                         "the last k actions")


def parse_options(raw: dict[str, Any]) -> dict[str, Any]:
    out = typed_options(raw, OPTIONS, "planner.options", "uct")
    from services.planner.uct import VANIR_SCALES

    if out.get("vanir_scale", "mean") not in VANIR_SCALES:
        raise ValueError(f"planner.options.vanir_scale: {out['vanir_scale']!r} is not one of "
                         f"{', '.join(VANIR_SCALES)}")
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
            ee_known=opts.get("ee_known", False),
            vanir_known=opts.get("vanir_known", False),
            vanir_scale=opts.get("vanir_scale", "mean"),
        )
        from services.planner.uct import resolve_nstates

        self.spec = spec
        self.budget = budget_rollouts
        self.history = opts.get("history", 0)
        nstates = opts.get("nstates", DEFAULT_NSTATES.get(spec.name, 10))
        try:
            self.nstates = resolve_nstates(nstates, spec.dim)
        except ValueError as exc:
            raise ValueError(f"planner.options.nstates: {exc}") from None
        self.slice_s = opts.get("slice_s", 0.02)
        # Real time: least seconds between policy messages (None: 0 when the control
        # period is 50 ms or more, else 30 ms). Each message costs the actor ~0.1 ms of
        # CPU; above 20 Hz the actor acts on rows planned before its state arrived (the
        # root's likely successors), so slices' rows can go out together, every 30 ms.
        self.publish_s: float | None = opts.get("publish_s")
        self._held: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._last_publish = -float("inf")
        self.planner = UCTPlanner(spec, gamma=cfg.gamma, lam=opts.get("lam", 0.1),
                                  max_depth=opts.get("max_depth", 200), seed=cfg.seed,
                                  exploration=exploration, history=self.history,
                                  nstates=self.nstates, max_states=opts.get("max_states"),
                                  exact_k=opts.get("exact_k"),
                                  exact_stays=opts.get("exact_stays", False),
                                  coupled=opts.get("coupled", False))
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

    def table_stats(self) -> dict[str, int]:
        """The search table's size and the states it has dropped at its bound."""
        return {"table_states": self.planner.num_states,
                "evicted_states": self.planner.evicted_states}

    @property
    def busy(self) -> bool:
        """True while there is planning left to do (the service then does not wait)."""
        if not self._has_model or not self._has_root:
            return False
        return self.budget is None or self._done_here < self.budget

    def load_model(self, model: dict[str, Any]) -> None:
        from shared.snapshots.forest import ForestSnapshot

        snap = ForestSnapshot.from_dict(model)
        if snap.history != self.history:
            raise ValueError(f"the model has history {snap.history} (learner.options.history) "
                             f"but planner.options.history is {self.history}: set both to the "
                             "same k")
        self._model_version += 1
        self.planner.set_model(snap, self._model_version)
        self._has_model = True

    def step(self, root: np.ndarray | None, root_changed: bool, model_changed: bool,
             budget_s: float, history: tuple[int, ...] = ()) -> PolicyRows | None:
        self._has_root = root is not None
        if root is None or not self._has_model:
            return None
        if root_changed or model_changed:
            self._done_here = 0  # count rollouts from this root with this model
        if self.budget is not None:
            if self._done_here >= self.budget:
                return None
            done = self.planner.plan(root, max_rollouts=self.budget - self._done_here,
                                     history=history)
        else:
            deadline = time.perf_counter() + min(budget_s, self.slice_s)
            done = self.planner.plan(root, deadline_s=deadline, history=history)
        self._done_here += done
        self._updates += done
        states, q = root[None, :].copy(), self.planner.q_values(root, history)[None, :]
        if self.budget is not None:
            return PolicyRows(states, q, full=False, complete=False, rollouts=self._done_here)
        if self.neighbours:
            # Real time: also the most-visited states of the search tree, which include
            # the root's likely successors, so the actor holds values for its next state
            # before the planner has seen it.
            extra_s, extra_q = self._most_visited(self.neighbours)
            states, q = np.vstack([extra_s, states]), np.vstack([extra_q, q])
        return self._throttled(states, q, budget_s)

    def _throttled(self, states: np.ndarray, q: np.ndarray, period_s: float
                   ) -> PolicyRows | None:
        interval = self.publish_s if self.publish_s is not None else (
            0.0 if period_s >= 0.05 else 0.03)
        for row_s, row_q in zip(states, q, strict=True):
            self._held[(row_s + 0.0).tobytes()] = (row_s, row_q)  # newest wins
        now = time.perf_counter()
        if now - self._last_publish < interval:
            return None
        self._last_publish = now
        held, self._held = self._held, {}
        rows = list(held.values())
        return PolicyRows(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                          full=False, complete=False, rollouts=self._done_here)

    def _most_visited(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        n = self.planner.num_states
        visits = self.planner._ns[:n]  # noqa: SLF001 - read-only view of the search tree
        top = np.argsort(visits)[::-1][:k]
        dim = self.spec.dim
        return (self.planner._states[top, :dim].copy(),  # noqa: SLF001
                self.planner._q[top].copy())  # noqa: SLF001
