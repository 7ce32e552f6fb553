"""What every planner core offers the planner service (and the local runner).

A core is handed models and the actor's current state and decides what to publish; the
service only moves messages. ``step`` is called in a loop and must return within about
``budget_s`` so the service stays responsive to new models and states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass
class PolicyRows:
    states: np.ndarray
    q: np.ndarray
    full: bool
    complete: bool
    rollouts: int
    grid: dict[str, Any] | None = None  # q per node of this grid (``Grid.to_dict()``)


class PlannerCore(Protocol):
    @property
    def has_model(self) -> bool:
        """True once a model has been loaded (a budgeted step plans on one)."""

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
