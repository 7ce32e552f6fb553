"""Inverted pendulum balancing (Lagoudakis & Parr 2003), as GP-RMAX uses it.

A pole on a cart; the agent pushes the cart to keep the pole up. State ``[theta,
theta_dot]`` (continuous; theta in radians from upright). Actions 0, 1, 2 push with
u = -50, 0, +50 N; stochastic: plus uniform noise in [-10, 10] N. With g 9.8, pole mass
m 2 kg, cart mass M 8 kg, pole length l 0.5 m and alpha = 1 / (m + M)::

    theta_ddot = (g sin th - alpha m l th_dot^2 sin(2 th) / 2 - alpha cos(th) u)
                 / (4 l / 3 - alpha m l cos^2 th)

integrated over each 0.1 s step by one classical Runge-Kutta (RK4) step, u held constant.
The pole falls when |theta| > pi / 2: reward -1 and the episode ends; every other step
rewards 0 (declared as the env's ``reward_model``). Start: theta and theta_dot uniform in
+-0.1 (the deterministic variant too; only the force loses its noise). ``max_steps``
(default 3000, 5 minutes of balancing) ends an episode as truncated, a time limit.

Feature ranges are what the dynamics reach, measured by propagating the reachable set from
the start box under every force in [-60, 60] N: while the pole is up |theta_dot| stays
below 7.3 rad/s; the step that lets it fall reaches |theta| 2.39 and |theta_dot| 9.3. So
theta_dot is clipped to +-10 and the fallen pole's theta to +-2.5, bounds no measured run
reached; the declared ranges are those.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec, RewardModel

ACTION_NAMES = ("push_left", "none", "push_right")
FORCES = (-50.0, 0.0, 50.0)
FORCE_NOISE = 10.0  # half-width of the uniform force noise
GRAVITY = 9.8
POLE_MASS = 2.0
CART_MASS = 8.0
LENGTH = 0.5
ALPHA = 1.0 / (POLE_MASS + CART_MASS)
DT = 0.1
FALLEN = math.pi / 2
THETA_RANGE = 2.5
THETA_DOT_LIMIT = 10.0
START = 0.1  # half-width of the uniform start box
MAX_STEPS = 3000

REWARD_MODEL = RewardModel(reward="where(abs(y[0]) > pi / 2, -1, 0)",
                           terminal="abs(y[0]) > pi / 2")


def angular_acceleration(theta: float, theta_dot: float, force: float) -> float:
    """theta_ddot of the pole under a cart force ``force`` (N)."""
    cos = math.cos(theta)
    num = (GRAVITY * math.sin(theta)
           - ALPHA * POLE_MASS * LENGTH * theta_dot * theta_dot * math.sin(2.0 * theta) / 2.0
           - ALPHA * cos * force)
    return num / (4.0 * LENGTH / 3.0 - ALPHA * POLE_MASS * LENGTH * cos * cos)


def rk4_step(theta: float, theta_dot: float, force: float) -> tuple[float, float]:
    """One RK4 step of length DT of (theta, theta_dot), unclipped."""
    def deriv(th: float, thd: float) -> tuple[float, float]:
        return thd, angular_acceleration(th, thd, force)

    k1 = deriv(theta, theta_dot)
    k2 = deriv(theta + DT / 2 * k1[0], theta_dot + DT / 2 * k1[1])
    k3 = deriv(theta + DT / 2 * k2[0], theta_dot + DT / 2 * k2[1])
    k4 = deriv(theta + DT * k3[0], theta_dot + DT * k3[1])
    return (theta + DT / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            theta_dot + DT / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def fallen(theta: float) -> bool:
    return abs(theta) > FALLEN


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def _fallen_problem(values: np.ndarray) -> str | None:
    return "the pole has already fallen" if fallen(float(values[0])) else None


class Pendulum(BuiltinEnv):
    """The inverted pendulum; see the module docstring."""

    def __init__(self, stochastic: bool = True, max_steps: int = MAX_STEPS,
                 seed: int | None = None) -> None:
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: no cap), got {max_steps}")
        self.stochastic = bool(stochastic)
        self.max_steps = int(max_steps)
        spec = EnvSpec(
            name="pendulum",
            num_actions=3,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="theta", min=-THETA_RANGE, max=THETA_RANGE, discrete=False),
                FeatureSpec(name="theta_dot", min=-THETA_DOT_LIMIT, max=THETA_DOT_LIMIT,
                            discrete=False),
            ),
            reward_min=-1.0,
            reward_max=0.0,
            stochastic=self.stochastic,
            episodic=True,
            reward_model=REWARD_MODEL,
        )
        super().__init__(spec, seed)
        self._theta = self._theta_dot = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self._theta, self._theta_dot])

    def set_state(self, state: Any) -> None:
        """Put the pole in a state where it has not fallen (for tests and model checks)."""
        values = self._checked_state(state, problem_of=_fallen_problem)
        self._theta, self._theta_dot = float(values[0]), float(values[1])
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        self.set_state(self._rng.uniform(-START, START, size=2))
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        force = FORCES[a]
        if self.stochastic:
            force += float(self._rng.uniform(-FORCE_NOISE, FORCE_NOISE))
        theta, theta_dot = rk4_step(self._theta, self._theta_dot, force)
        self._theta, self._theta_dot = _clip(theta, THETA_RANGE), _clip(theta_dot,
                                                                         THETA_DOT_LIMIT)
        self._done = fallen(self._theta)
        truncated = self._time_up(self.max_steps) and not self._done
        return self._obs(), -1.0 if self._done else 0.0, self._done, truncated, {}
