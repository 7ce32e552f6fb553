"""A model written out on a grid of states: what a grid planner needs and nothing more.

At every node x_i of the grid and every action a: the predicted next state f(x_i, a), the
reward, the probability the episode ends, and the model's uncertainty c in [0, 1] (1:
nothing is known there, the planner values the pair at V_MAX). GP-RMAX's learner writes its
Gaussian processes' predictions in this form, so the planner never sees the training set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.grid import Grid

KIND = "grid_model"


@dataclass(frozen=True)
class GridModel:
    grid: Grid
    next_states: np.ndarray  # (N, A, D)
    reward: np.ndarray  # (N, A)
    terminal: np.ndarray  # (N, A), probability of ending
    uncertainty: np.ndarray  # (N, A) in [0, 1]

    def __post_init__(self) -> None:
        n, d = self.grid.size, self.grid.dim
        succ = np.asarray(self.next_states, dtype=np.float64)
        if succ.ndim != 3 or succ.shape[0] != n or succ.shape[2] != d:
            raise ValueError(f"next_states has shape {succ.shape}, expected ({n}, A, {d})")
        na = succ.shape[1]
        if na < 1:
            raise ValueError("a grid model needs at least one action")
        arrays = {"next_states": succ}
        for name in ("reward", "terminal", "uncertainty"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (n, na):
                raise ValueError(f"{name} has shape {value.shape}, expected ({n}, {na})")
            arrays[name] = value
        for name, value in arrays.items():
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} contains NaN or infinity")
        for name in ("terminal", "uncertainty"):
            value = arrays[name]
            if value.size and (value.min() < 0.0 or value.max() > 1.0):
                raise ValueError(f"{name} must lie in [0, 1]")
        for name, value in arrays.items():
            object.__setattr__(self, name, value)

    @property
    def num_actions(self) -> int:
        return int(self.next_states.shape[1])

    def to_dict(self) -> dict[str, Any]:
        return {"kind": KIND, "grid": self.grid.to_dict(), "next_states": self.next_states,
                "reward": self.reward, "terminal": self.terminal,
                "uncertainty": self.uncertainty}

    @classmethod
    def from_dict(cls, data: Any) -> GridModel:
        """The model :meth:`to_dict` wrote, checked (ValueError says what is wrong)."""
        if not isinstance(data, dict) or data.get("kind") != KIND:
            raise ValueError(f"not a grid model (expected kind {KIND!r})")
        missing = [k for k in ("grid", "next_states", "reward", "terminal", "uncertainty")
                   if k not in data]
        if missing:
            raise ValueError(f"grid model is missing {', '.join(missing)}")
        return cls(Grid.from_dict(data["grid"]), data["next_states"], data["reward"],
                   data["terminal"], data["uncertainty"])
