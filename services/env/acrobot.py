"""Acrobot swing-up (Sutton & Barto 1998, after Spong 1995; Sutton 1996's constants).

Two links hang from a fixed joint; only the joint between them is driven. The agent swings
the tip up above the height of one link over the fixed joint. State ``[theta1, theta2,
theta1_dot, theta2_dot]``: theta1 the first link's angle from hanging straight down,
theta2 the second link's angle relative to the first (both wrapped to [-pi, pi]), their
rates clipped to +-4 pi and +-9 pi rad/s. Actions 0, 1, 2 apply torque tau = -1, 0, +1 at
the middle joint. Both links: mass 1 kg, length 1 m, centre of mass 0.5 m from their
joint, moment of inertia 1; g 9.8. With those (m1 = m2 = m, l1 = l, lc1 = lc2 = lc,
I1 = I2 = I)::

    d1 = m lc^2 + m (l^2 + lc^2 + 2 l lc cos t2) + 2 I
    d2 = m (lc^2 + l lc cos t2) + I
    phi2 = m lc g cos(t1 + t2 - pi/2)
    phi1 = -m l lc t2_dot^2 sin t2 - 2 m l lc t2_dot t1_dot sin t2
           + (m lc + m l) g cos(t1 - pi/2) + phi2
    t2_ddot = (tau + d2 / d1 phi1 - m l lc t1_dot^2 sin t2 - phi2) / (m lc^2 + I - d2^2 / d1)
    t1_ddot = -(d2 t2_ddot + phi1) / d1

Each 0.2 s step is four Euler substeps of 0.05 s (Sutton & Barto's: an action every four
simulation steps), each updating the rates from the accelerations (then clipping them) and
then the angles from the new rates; the angles are wrapped after the fourth substep.

Reward -1 per step; the episode ends when the tip's height -cos(t1) - cos(t1 + t2)
exceeds 1, and that step rewards 0 (as gymnasium's Acrobot, and this repo's Mountain Car:
reaching the goal costs nothing), declared as the env's ``reward_model``. There is no
noise: ``deterministic`` is accepted for uniformity. Start: all four values uniform in
+-0.1 (hanging at rest, slightly disturbed). ``max_steps`` (default 0: none) ends an
episode as truncated; the run's own step cap applies on top. The feature ranges are exact:
the wrap and the clips.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec, RewardModel

ACTION_NAMES = ("torque_neg", "none", "torque_pos")
TORQUES = (-1.0, 0.0, 1.0)
MASS = 1.0
LENGTH = 1.0
COM = 0.5  # distance of each link's centre of mass from its joint
INERTIA = 1.0
GRAVITY = 9.8
DT = 0.2
SUBSTEPS = 4
THETA1_DOT_LIMIT = 4.0 * math.pi
THETA2_DOT_LIMIT = 9.0 * math.pi
START = 0.1
GOAL_HEIGHT = 1.0

REWARD_MODEL = RewardModel(reward="where(-cos(y[0]) - cos(y[0] + y[1]) > 1, 0, -1)",
                           terminal="-cos(y[0]) - cos(y[0] + y[1]) > 1")

State = tuple[float, float, float, float]


def accelerations(t1: float, t2: float, t1_dot: float, t2_dot: float,
                  torque: float) -> tuple[float, float]:
    """(theta1_ddot, theta2_ddot) under ``torque`` at the middle joint."""
    m, lc, ln, inertia, g = MASS, COM, LENGTH, INERTIA, GRAVITY
    d1 = m * lc**2 + m * (ln**2 + lc**2 + 2 * ln * lc * math.cos(t2)) + 2 * inertia
    d2 = m * (lc**2 + ln * lc * math.cos(t2)) + inertia
    phi2 = m * lc * g * math.cos(t1 + t2 - math.pi / 2)
    phi1 = (-m * ln * lc * t2_dot**2 * math.sin(t2)
            - 2 * m * ln * lc * t2_dot * t1_dot * math.sin(t2)
            + (m * lc + m * ln) * g * math.cos(t1 - math.pi / 2) + phi2)
    t2_ddot = ((torque + d2 / d1 * phi1 - m * ln * lc * t1_dot**2 * math.sin(t2) - phi2)
               / (m * lc**2 + inertia - d2**2 / d1))
    t1_ddot = -(d2 * t2_ddot + phi1) / d1
    return t1_ddot, t2_ddot


def wrap(angle: float) -> float:
    """``angle`` in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def euler_step(state: State, torque: float) -> State:
    """One 0.2 s step: four clipped Euler substeps, then the angles wrapped."""
    t1, t2, t1_dot, t2_dot = state
    h = DT / SUBSTEPS
    for _ in range(SUBSTEPS):
        t1_ddot, t2_ddot = accelerations(t1, t2, t1_dot, t2_dot, torque)
        t1_dot = _clip(t1_dot + h * t1_ddot, THETA1_DOT_LIMIT)
        t2_dot = _clip(t2_dot + h * t2_ddot, THETA2_DOT_LIMIT)
        t1 += h * t1_dot
        t2 += h * t2_dot
    return wrap(t1), wrap(t2), t1_dot, t2_dot


def tip_height(t1: float, t2: float) -> float:
    """The tip's height above the fixed joint (link lengths 1)."""
    # numpy's cos, as the reward model's expression evaluates it, so both agree exactly
    return float(-np.cos(t1) - np.cos(t1 + t2))


def reached(state: State) -> bool:
    return tip_height(state[0], state[1]) > GOAL_HEIGHT


def _reached_problem(values: np.ndarray) -> str | None:
    return "the tip is already up" if reached(tuple(values)) else None


class Acrobot(BuiltinEnv):
    """The Acrobot; see the module docstring."""

    def __init__(self, max_steps: int = 0, seed: int | None = None) -> None:
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: no cap), got {max_steps}")
        self.max_steps = int(max_steps)
        spec = EnvSpec(
            name="acrobot",
            num_actions=3,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="theta1", min=-math.pi, max=math.pi, discrete=False),
                FeatureSpec(name="theta2", min=-math.pi, max=math.pi, discrete=False),
                FeatureSpec(name="theta1_dot", min=-THETA1_DOT_LIMIT, max=THETA1_DOT_LIMIT,
                            discrete=False),
                FeatureSpec(name="theta2_dot", min=-THETA2_DOT_LIMIT, max=THETA2_DOT_LIMIT,
                            discrete=False),
            ),
            reward_min=-1.0,
            reward_max=0.0,
            stochastic=False,
            episodic=True,
            reward_model=REWARD_MODEL,
        )
        super().__init__(spec, seed)
        self._state: State = (0.0, 0.0, 0.0, 0.0)

    def _obs(self) -> np.ndarray:
        return np.array(self._state, dtype=np.float64)

    def set_state(self, state: Any) -> None:
        """Put the acrobot in a state short of the goal (for tests and model checks)."""
        values = self._checked_state(state, problem_of=_reached_problem)
        self._state = (float(values[0]), float(values[1]), float(values[2]),
                       float(values[3]))
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        self.set_state(self._rng.uniform(-START, START, size=4))
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        self._state = euler_step(self._state, TORQUES[a])
        self._done = reached(self._state)
        truncated = self._time_up(self.max_steps) and not self._done
        return self._obs(), 0.0 if self._done else -1.0, self._done, truncated, {}
