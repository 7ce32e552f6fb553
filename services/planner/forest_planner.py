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
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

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


def forest_planner(spec: EnvSpec, learner_options: Any) -> PlannerChoice | None:
    """value iteration with explicit exploration (ee_reward -0.5, exact_k 1, ee_unsure)
    where the env's features are all discrete and span at most max_states (20,000) states
    and the model takes no action history; UCT with VANIR (v 1, n 3) on a joint model where
    they are discrete, span more and no reward is negative; otherwise the agent's own
    planner."""
    if getattr(learner_options, "history", 0):
        return None  # value iteration plans over states, not action histories
    states = enumerable_states(spec)
    bound = ValueIterationOptions().max_states
    if states is None:
        return None
    if states > bound:
        if spec.reward_min < 0:
            return None
        return PlannerChoice("uct", VANIR_PRESETS,
                             f"{states} discrete states and no negative reward: UCT with "
                             "VANIR's bonuses on a joint model", JOINT_MODEL)
    return PlannerChoice("value_iteration", EXPLORATION_PRESETS,
                         f"{states} discrete states (at most {bound}): value iteration with "
                         "explicit exploration")
