"""The planner a TEXPLORE forest gets when the user names none, chosen from the env's
description (never its name).

A state space of discrete features small enough to list in full is solved exactly by value
iteration on the forest, with explicit exploration of the pairs never tried: every state's
value is exact, so an untried pickup two cells away is weighed against the known cost of
walking there, which UCT's sampled rollouts at a few per action do not settle (stochastic
Taxi, 6,000 steps: UCT -4,794, value iteration with exploration -3,024; with the env's
relations -736). Anything continuous, larger, or with action histories in the model's
input keeps UCT, which plans from the current state only and within any time budget.

A discrete state space too large to list whose rewards are never negative (no step cost:
Light World's 0 a step and +10 a room) gives greedy planning nothing to pursue until a
reward is found, so UCT explores there with VANIR's variance and novelty bonuses, on a
model that learns the state's change jointly: on a factored model the rollouts combine
per-feature changes into states no step makes, and the novelty bonus is earned in those
invented states (Light World, 2,000 steps, 6 seeds: greedy on the factored model leaves
the first room once in 6 runs; VANIR on the joint model every time, +23 against +1.7).

A continuous state of few features whose declared reward model ends the episode at its
best reward (a goal to reach, every other step a cost) is seen through bins: 10 per
continuous feature, one centred on 0, while the grid has at most 1,000 cells. C4.5 trees
then learn each cell's effects from every visit to it, with leaves shrunk towards their
parents (``leaf_shrink`` 2) so that a rare way out of a cell keeps a small probability,
and UCT plans greedily (value iteration's explicit exploration would tour every cell).
On Mountain Car, 3,000 steps, 300 rollouts an action, 6 seeds: episodes 1-10 -144
against -444 for M5 trees on the real state; on Puddle World (its real-valued reward
learned by M5 trees of the bins), 3,200 steps, 6 seeds: 69 goals against 6.8. Where the
end is a failure (a pole that falls) the task is to hold a precise state, which cells of
that size blur (the pendulum, episodes 11-20, 3 seeds: 11 steps balanced in bins, 46 on
the real state); more features, or no declared reward model (the car, Cart-Pole), keep
M5 trees on the real state too.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from services.planner.vi_core import ValueIterationOptions
from shared.description import EnvSpec


@dataclass(frozen=True)
class PlannerChoice:
    """A planner chosen for an env: its name, the options it starts from, and why."""

    planner: str
    presets: Mapping[str, Any] = field(default_factory=dict)
    why: str = ""
    # Learner options the choice needs, under whatever the user set.
    learner_presets: Mapping[str, Any] = field(default_factory=dict)
    # Env options the choice needs (how the agent sees the state), under the user's.
    env_presets: Mapping[str, str] = field(default_factory=dict)


def enumerable_states(spec: EnvSpec) -> int | None:
    """How many states the spec's discrete features span (the product of their ranges),
    or None when a feature is continuous."""
    count = 1
    for feature in spec.features:
        if not feature.discrete:
            return None
        count *= int(round(feature.max - feature.min)) + 1
    return count


# The explicit exploration value iteration runs with when it is chosen for the user.
EXPLORATION_PRESETS: Mapping[str, Any] = {"exploration": "ee", "ee_reward": -0.5, "exact_k": 1.0,
                                          "ee_unsure": True}


# What UCT explores with on a large discrete space without step costs, and its model.
VANIR_PRESETS: Mapping[str, Any] = {"exploration": "vanir", "variance": 1.0, "novelty": 3.0}
JOINT_MODEL: Mapping[str, Any] = {"joint": True}
# A small continuous state with a declared goal, seen through bins.
BINNED_VIEW: Mapping[str, str] = {"bins": "10", "bin_align": "zero"}
BINNED_MODEL: Mapping[str, Any] = {"leaf_shrink": 2.0}
BINS_PER_FEATURE, MAX_BINNED_CELLS = 10, 1_000


def ends_at_goal(spec: EnvSpec, points: int = 11) -> bool:
    """Whether the env's declared reward model ends episodes at its best reward: the mean
    reward of the ending states of a grid over the features (``points`` a feature, bounds
    included) above that of the others. False without a reward model or an ending state."""
    model = spec.reward_model
    if model is None:
        return False
    axes = [np.linspace(f.min, f.max, points) for f in spec.features]
    states = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    reward, ends = model.evaluate(states, np.zeros(len(states), dtype=np.int64), states)
    ending = ends >= 0.5
    if not ending.any() or ending.all():
        return False
    return bool(reward[ending].mean() > reward[~ending].mean())


def binned_cells(spec: EnvSpec) -> int | None:
    """How many cells the state has seen in 10 bins per continuous feature, or None when
    no feature is continuous."""
    if all(feature.discrete for feature in spec.features):
        return None
    cells = 1
    for feature in spec.features:
        cells *= (BINS_PER_FEATURE if not feature.discrete
                  else int(round(feature.max - feature.min)) + 1)
    return cells


def forest_planner(spec: EnvSpec, learner_options: Any) -> PlannerChoice | None:
    """value iteration with explicit exploration (ee_reward -0.5, exact_k 1, ee_unsure)
    where the env's features are all discrete and span at most max_states (20,000) states
    and the model takes no action history; UCT with VANIR (v 1, n 3) on a joint model where
    they are discrete, span more and no reward is negative; greedy UCT on C4.5 trees of the
    state seen in 10 zero-centred bins per feature (leaf_shrink 2) where some are continuous,
    the bins make at most 1,000 cells and the declared reward model ends at a goal;
    otherwise the agent's own planner."""
    if getattr(learner_options, "history", 0):
        return None  # value iteration plans over states, not action histories
    states = enumerable_states(spec)
    bound = ValueIterationOptions().max_states
    if states is None:
        cells = binned_cells(spec)
        if cells is None or cells > MAX_BINNED_CELLS or not ends_at_goal(spec):
            return None
        return PlannerChoice("uct", {}, f"{cells} cells of 10 bins per continuous feature "
                             "and a goal to reach: UCT, greedy, on C4.5 trees of the bins "
                             "(leaf_shrink 2)", BINNED_MODEL, BINNED_VIEW)
    if states > bound:
        if spec.reward_min < 0:
            return None
        return PlannerChoice("uct", VANIR_PRESETS,
                             f"{states} discrete states and no negative reward: UCT with "
                             "VANIR's bonuses on a joint model", JOINT_MODEL)
    return PlannerChoice("value_iteration", EXPLORATION_PRESETS,
                         f"{states} discrete states (at most {bound}): value iteration with "
                         "explicit exploration")
