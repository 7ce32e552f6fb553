"""Cart-Pole balancing, as in docs/algorithms.md, with the standard equations of motion.

State ``[x, x_dot, theta, theta_dot]`` (continuous; theta in radians, positive leaning
towards +x). Actions 0 and 1 push the cart with -10 N and +10 N; stochastic: plus uniform
noise in [-5, 5] N. Dynamics: Barto, Sutton & Anderson (1983) without friction, as
corrected by Florian (2007) and used by Sutton & Barto and gymnasium; cart 1.0 kg, pole
0.1 kg, half-length 0.5 m, g 9.8, explicit Euler with dt 0.02 s in the order x, x_dot,
theta, theta_dot (each position advanced with the old velocity). x_dot is clipped to +-3,
theta_dot to +-pi.

Reward +1 per step that does not end the episode, 0 on the step that does: |x| > 2.4 or
|theta| > 12 degrees. Start: x, x_dot uniform in +-0.5, theta, theta_dot uniform in
+-0.0625 (for the deterministic variant too; only the force loses its noise).

Feature ranges include the terminal states: one Euler step moves x by at most 3 x 0.02
beyond 2.4 (inside the reference's +-2.5) and theta by at most pi x 0.02 beyond
12 degrees, so theta's declared range is +-(12 deg + 0.02 pi), about +-0.272 rad.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

ACTION_NAMES = ("push_left", "push_right")
GRAVITY = 9.8
CART_MASS = 1.0
POLE_MASS = 0.1
TOTAL_MASS = CART_MASS + POLE_MASS
HALF_LENGTH = 0.5
POLE_MASS_LENGTH = POLE_MASS * HALF_LENGTH
FORCE = 10.0
FORCE_NOISE = 5.0  # half-width of the uniform force noise
DT = 0.02
X_LIMIT = 2.4
X_RANGE = 2.5
X_DOT_LIMIT = 3.0
THETA_LIMIT = math.radians(12.0)
THETA_DOT_LIMIT = math.pi
THETA_RANGE = THETA_LIMIT + DT * THETA_DOT_LIMIT


def accelerations(theta: float, theta_dot: float, force: float) -> tuple[float, float]:
    """(x_ddot, theta_ddot) of the frictionless cart-pole under ``force``."""
    cos, sin = math.cos(theta), math.sin(theta)
    temp = (force + POLE_MASS_LENGTH * theta_dot * theta_dot * sin) / TOTAL_MASS
    theta_acc = (GRAVITY * sin - cos * temp) / (
        HALF_LENGTH * (4.0 / 3.0 - POLE_MASS * cos * cos / TOTAL_MASS))
    x_acc = temp - POLE_MASS_LENGTH * theta_acc * cos / TOTAL_MASS
    return x_acc, theta_acc


def euler_step(state: tuple[float, float, float, float], force: float
               ) -> tuple[float, float, float, float]:
    """One clipped Euler step of length DT."""
    x, x_dot, theta, theta_dot = state
    x_acc, theta_acc = accelerations(theta, theta_dot, force)
    x = x + DT * x_dot
    x_dot = min(max(x_dot + DT * x_acc, -X_DOT_LIMIT), X_DOT_LIMIT)
    theta = theta + DT * theta_dot
    theta_dot = min(max(theta_dot + DT * theta_acc, -THETA_DOT_LIMIT), THETA_DOT_LIMIT)
    return x, x_dot, theta, theta_dot


def failed(state: tuple[float, float, float, float]) -> bool:
    return abs(state[0]) > X_LIMIT or abs(state[2]) > THETA_LIMIT


def _failed_problem(values: np.ndarray) -> str | None:
    return "that state has already failed" if failed(tuple(values)) else None


class CartPole(BuiltinEnv):
    """Cart-Pole; see the module docstring."""

    def __init__(self, stochastic: bool = True, seed: int | None = None) -> None:
        self.stochastic = bool(stochastic)
        spec = EnvSpec(
            name="cartpole",
            num_actions=2,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="x", min=-X_RANGE, max=X_RANGE, discrete=False),
                FeatureSpec(name="x_dot", min=-X_DOT_LIMIT, max=X_DOT_LIMIT, discrete=False),
                FeatureSpec(name="theta", min=-THETA_RANGE, max=THETA_RANGE, discrete=False),
                FeatureSpec(name="theta_dot", min=-THETA_DOT_LIMIT, max=THETA_DOT_LIMIT,
                            discrete=False),
            ),
            reward_min=0.0,
            reward_max=1.0,
            stochastic=self.stochastic,
            episodic=True,
        )
        super().__init__(spec, seed)
        self._state = (0.0, 0.0, 0.0, 0.0)

    def _obs(self) -> np.ndarray:
        return np.array(self._state, dtype=np.float64)

    def set_state(self, state: Any) -> None:
        """Put the cart-pole in a non-terminal ``state`` (for tests and model checks)."""
        values = self._checked_state(state, problem_of=_failed_problem)
        self._state = tuple(float(v) for v in values)  # type: ignore[assignment]
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        u = self._rng.uniform
        self.set_state([u(-0.5, 0.5), u(-0.5, 0.5), u(-0.0625, 0.0625), u(-0.0625, 0.0625)])
        return self._obs(), {}

    def seed_experiences(self) -> list[Transition]:
        """The reference's four hints near failure, each a noiseless push: the cart at
        either end of the track, and the pole leaning far either way."""
        hints = []
        for state, action in (((-2.4, -0.1, 0.0, 0.0), 0), ((2.4, 0.2, 0.1, 0.2), 1),
                              ((0.4, 0.3, 0.2, 0.3), 0), ((-0.3, 0.05, -0.2, -0.4), 1)):
            s2 = euler_step(state, FORCE if action == 1 else -FORCE)
            done = failed(s2)
            hints.append(Transition(np.array(state), action, 0.0 if done else 1.0,
                                    np.array(s2), done))
        return hints

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        force = FORCE if a == 1 else -FORCE
        if self.stochastic:
            force += float(self._rng.uniform(-FORCE_NOISE, FORCE_NOISE))
        self._state = euler_step(self._state, force)
        self._done = failed(self._state)
        return self._obs(), 0.0 if self._done else 1.0, self._done, False, {}
