"""Mountain Car (Sutton & Barto 1998), as in docs/algorithms.md, with an optional observation
delay.

State ``[position, velocity]`` (continuous), position in [-1.2, 0.6], velocity in
[-0.07, 0.07]. Actions 0, 1, 2 push with a = -1, 0, +1; stochastic: a plus uniform noise
in [-0.5, 0.5]. Each step: v <- clip(v + 0.001 a - 0.0025 cos(3 p)), then p <- clip(p + v)
with the *new* v (Sutton & Barto's order; the reference adds the old v); reaching the left
wall zeroes v. Reward -1 per step, 0 and terminal when p >= 0.6. Start uniform over
[-1.2, 0.6) x [-0.07, 0.07], for the deterministic variant too (only the moves lose their
noise, as in Taxi); ``start = "valley"``: at rest, p uniform in [-0.6, -0.4].

The reward and termination are declared as the env's ``reward_model`` (without a delay).

``delay d``: the agent observes the state from d steps ago (the first d observations of an
episode repeat the start state). The car itself is not delayed: the episode ends, with
reward 0, on the step the true car reaches the goal, even though that step's observation
is still d steps old. ``info["true_state"]`` carries the undelayed state.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec, RewardModel
from shared.transition import Transition

ACTION_NAMES = ("left", "none", "right")
POS_MIN, POS_MAX = -1.2, 0.6
VEL_MIN, VEL_MAX = -0.07, 0.07
GOAL = 0.6
POWER = 0.001
GRAVITY = 0.0025
NOISE = 0.5  # half-width of the uniform action noise
# Where episodes start: anywhere in the box (the reference's), or at rest in the valley,
# position uniform in [-0.6, -0.4] (Sutton & Barto's, the usual start of the GP-RMAX and
# SARSA(lambda) comparisons).
STARTS = ("anywhere", "valley")
VALLEY = (-0.6, -0.4)
REWARD_MODEL = RewardModel(reward="where(y[0] >= 0.6, 0, -1)", terminal="y[0] >= 0.6")


def car_step(pos: float, vel: float, push: float) -> tuple[float, float]:
    """One noiseless update for a push of ``push`` (-1..1 plus any noise)."""
    vel = min(max(vel + POWER * push - GRAVITY * math.cos(3.0 * pos), VEL_MIN), VEL_MAX)
    pos = pos + vel
    if pos <= POS_MIN:
        pos, vel = POS_MIN, 0.0  # the inelastic left wall
    return min(pos, POS_MAX), vel


class MountainCar(BuiltinEnv):
    """Mountain Car; see the module docstring."""

    def __init__(self, stochastic: bool = True, delay: int = 0, seed: int | None = None,
                 start: str = "anywhere") -> None:
        if delay < 0:
            raise ValueError(f"delay must be >= 0, got {delay}")
        if start not in STARTS:
            raise ValueError(f"start must be one of {', '.join(STARTS)}, got {start!r}")
        self.start = start
        self.stochastic = bool(stochastic)
        self.delay = int(delay)
        spec = EnvSpec(
            name="mountaincar",
            num_actions=3,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="position", min=POS_MIN, max=POS_MAX, discrete=False),
                FeatureSpec(name="velocity", min=VEL_MIN, max=VEL_MAX, discrete=False),
            ),
            reward_min=-1.0,
            reward_max=0.0,
            # A delayed observation hides the last d pushes, so even the noiseless car
            # looks stochastic from what the agent sees.
            stochastic=self.stochastic or self.delay > 0,
            episodic=True,
            # Delayed, the observed next state is not where the car is: the reward no
            # longer follows from the observed transition.
            reward_model=None if self.delay else REWARD_MODEL,
        )
        super().__init__(spec, seed)
        self._pos = self._vel = 0.0
        self._seen: deque[tuple[float, float]] = deque()

    def set_state(self, state: Any) -> None:
        """Put the car in ``state``; with a delay the history is refilled with it."""
        values = self._checked_state(state)
        self._pos, self._vel = float(values[0]), float(values[1])
        self._seen = deque([(self._pos, self._vel)] * self.delay)
        self._begin_episode()

    def seed_experiences(self) -> list[Transition]:
        """The reference's four hints, each a noiseless, undelayed step: a push right that
        reaches the goal from (0.58, 0.03), and one step of each action from a random state
        (drawn from the env's seed, so reproducible, and leaving the episodes alone)."""
        rng = self._hint_rng()

        def hint(pos: float, vel: float, action: int) -> Transition:
            pos2, vel2 = car_step(pos, vel, float(action - 1))
            return Transition(np.array([pos, vel]), action, 0.0 if pos2 >= GOAL else -1.0,
                              np.array([pos2, vel2]), pos2 >= GOAL)

        seeds = [hint(0.58, 0.03, 2)]
        for action in range(3):
            seeds.append(hint(float(rng.uniform(POS_MIN, POS_MAX)),
                              float(rng.uniform(VEL_MIN, VEL_MAX)), action))
        return seeds

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        if self.start == "valley":
            pos, vel = float(self._rng.uniform(*VALLEY)), 0.0
        else:
            pos = float(self._rng.uniform(POS_MIN, POS_MAX))
            vel = float(self._rng.uniform(VEL_MIN, VEL_MAX))
        self.set_state([pos, vel])
        return np.array([pos, vel]), {"true_state": np.array([pos, vel])}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        push = float(a - 1)
        if self.stochastic:
            push += float(self._rng.uniform(-NOISE, NOISE))
        self._pos, self._vel = car_step(self._pos, self._vel, push)
        self._done = self._pos >= GOAL
        true_state = np.array([self._pos, self._vel])
        obs = true_state
        if self.delay:
            self._seen.append((self._pos, self._vel))
            obs = np.array(self._seen.popleft())
        reward = 0.0 if self._done else -1.0
        return obs, reward, self._done, False, {"true_state": true_state}
