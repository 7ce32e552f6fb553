"""Puddle World (Sutton 1996; Boyan & Moore 1995), as in docs/algorithms.md.

State ``[x, y]`` in the unit square (continuous). Actions N, S, E, W move 0.05 along their
axis; stochastic: Gaussian noise (sigma 0.01) is added to each coordinate; positions are
clipped to [0, 1]. Two puddles of radius 0.1 lie around the segments (0.1, 0.75)-(0.45,
0.75) and (0.45, 0.4)-(0.45, 0.8); a step costs -1 plus -400 x depth for each puddle the new
position is in (depth = 0.1 - distance to the segment; where the puddles overlap both
count, so the worst step is -81). Reaching the goal, x + y >= 1.9, gives 0 and ends the
episode (the convention of the thesis's other goal tasks). Start uniform over the square
outside the goal (for the deterministic variant too; only the moves lose their noise).
The reward and termination are declared as the env's ``reward_model``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from services.env.grid import EAST, MOVE_NAMES, NORTH, SOUTH, WEST
from shared.description import EnvSpec, FeatureSpec, RewardModel

ACTION_NAMES = MOVE_NAMES  # the grid worlds' four moves, here in continuous steps
STEP = 0.05
NOISE_SIGMA = 0.01
DELTA = {NORTH: (0.0, STEP), SOUTH: (0.0, -STEP), EAST: (STEP, 0.0), WEST: (-STEP, 0.0)}
PUDDLES: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (
    ((0.1, 0.75), (0.45, 0.75)),
    ((0.45, 0.4), (0.45, 0.8)),
)
RADIUS = 0.1
PUDDLE_COST = 400.0
STEP_REWARD = -1.0
GOAL_SUM = 1.9




def _depth_expression(a: tuple[float, float], b: tuple[float, float]) -> str:
    """The depth of the next state ``y`` in the puddle around the axis-parallel segment
    ``a``-``b``, as a reward expression."""
    (ax, ay), (bx, by) = a, b
    nearest_x = f"clip(y[0], {min(ax, bx)}, {max(ax, bx)})"
    nearest_y = f"clip(y[1], {min(ay, by)}, {max(ay, by)})"
    distance = f"sqrt((y[0] - {nearest_x}) ** 2 + (y[1] - {nearest_y}) ** 2)"
    return f"maximum(0, {RADIUS} - {distance})"


def segment_distance(p: tuple[float, float], a: tuple[float, float],
                     b: tuple[float, float]) -> float:
    """Euclidean distance from point ``p`` to the segment ``a``-``b``."""
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    t = ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def puddle_penalty(x: float, y: float) -> float:
    """-400 x the summed depth of (x, y) in the puddles (0 outside them)."""
    depth = sum(max(0.0, RADIUS - segment_distance((x, y), a, b)) for a, b in PUDDLES)
    return -PUDDLE_COST * depth


def at_goal(x: float, y: float) -> bool:
    return x + y >= GOAL_SUM


# Both puddles are axis-parallel segments, so the distance to each is a clip and a root.
REWARD_MODEL = RewardModel(
    reward=f"where(y[0] + y[1] >= {GOAL_SUM}, 0, {STEP_REWARD} - {PUDDLE_COST} * ("
           + " + ".join(_depth_expression(a, b) for a, b in PUDDLES) + "))",
    terminal=f"y[0] + y[1] >= {GOAL_SUM}")


def _goal_problem(values: np.ndarray) -> str | None:
    return "that point is in the goal" if at_goal(values[0], values[1]) else None


class PuddleWorld(BuiltinEnv):
    """Puddle World; see the module docstring."""

    def __init__(self, stochastic: bool = True, seed: int | None = None) -> None:
        self.stochastic = bool(stochastic)
        spec = EnvSpec(
            name="puddleworld",
            num_actions=4,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="x", min=0.0, max=1.0, discrete=False),
                FeatureSpec(name="y", min=0.0, max=1.0, discrete=False),
            ),
            reward_min=STEP_REWARD - PUDDLE_COST * RADIUS * len(PUDDLES),
            reward_max=0.0,
            reward_continuous=True,  # -400 x depth inside a puddle
            stochastic=self.stochastic,
            episodic=True,
            reward_model=REWARD_MODEL,
        )
        super().__init__(spec, seed)
        self._x = self._y = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self._x, self._y])

    def set_state(self, state: Any) -> None:
        """Put the agent at a non-goal ``state`` (for tests and model checks)."""
        values = self._checked_state(state, problem_of=_goal_problem)
        self._x, self._y = float(values[0]), float(values[1])
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        while True:  # rejection: the goal corner is 0.5% of the square
            x, y = (float(v) for v in self._rng.random(2))
            if not at_goal(x, y):
                break
        self.set_state([x, y])
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        dx, dy = DELTA[a]
        if self.stochastic:
            nx, ny = self._rng.normal(0.0, NOISE_SIGMA, size=2)
            dx, dy = dx + float(nx), dy + float(ny)
        self._x = min(max(self._x + dx, 0.0), 1.0)
        self._y = min(max(self._y + dy, 0.0), 1.0)
        if at_goal(self._x, self._y):
            self._done = True
            return self._obs(), 0.0, True, False, {}
        return self._obs(), STEP_REWARD + puddle_penalty(self._x, self._y), False, False, {}
