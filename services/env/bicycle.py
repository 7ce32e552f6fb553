"""Bicycle balancing (Randlov & Alstrom 1998), Lagoudakis & Parr's (2003) balancing task.

A bicycle rides at a constant 10 km/h; the agent keeps it from falling over by turning the
handlebar and shifting the rider's weight. State ``[omega, omega_dot, theta, theta_dot]``:
the bicycle's tilt from vertical and its rate, the handlebar's angle and its rate (the
position and heading on the ground do not matter for balancing and are not simulated).

Actions (T, d), a torque T on the handlebar (N m) and the rider's centre of mass shifted
sideways by d (m). By default Lagoudakis & Parr's five: 0 (0, 0), 1 (-2, 0), 2 (+2, 0),
3 (0, -0.02), 4 (0, +0.02), one control at a time, which keeps the 20 models a
per-action learner fits (4 features x 5 actions) fewer than the 36 of Randlov & Alstrom's
nine; ``all_actions`` gives those nine: every T in {-2, 0, +2} with every d in
{-0.02, 0, +0.02}, numbered T-major. Stochastic: d plus uniform noise in [-0.02, 0.02]
(the rider is not perfectly still).

Constants: dt 0.01 s, v 10/3.6 m/s, g 9.82, height of the centre of mass h 0.94 m, its
distance above the saddle d_CM 0.3 m, horizontal distance from the front tyre's contact
to the centre of mass c 0.66 m, wheelbase l 1.11 m, tyre radius r 0.34 m, masses:
bicycle M_c 15 kg, tyre M_d 1.7 kg, rider M_p 60 kg (M = M_c + M_p); moments of
inertia I = 13/3 M_c h^2 + M_p (h + d_CM)^2 (bicycle and rider), I_dc = M_d r^2,
I_dv = 3/2 M_d r^2, I_dl = 1/2 M_d r^2 (tyre); the tyres spin at sigma_dot = v / r. With
phi = omega + atan(d / h) the tilt of the whole centre of mass and the curvatures of the
front tyre's, back tyre's and centre of mass's paths 1/r_f = |sin theta| / l,
1/r_b = |tan theta| / l, 1/r_CM = |tan theta| / sqrt((l - c)^2 tan^2 theta + l^2) (all 0
when theta = 0)::

    omega_ddot = (M h g sin phi - cos phi (I_dc sigma_dot theta_dot
                  + sign(theta) v^2 (M_d r (1/r_f + 1/r_b) + M h / r_CM))) / I
    theta_ddot = (T - I_dv sigma_dot omega_dot) / I_dl

Each step is one Euler step in Randlov & Alstrom's order: omega_dot from omega_ddot, then
omega from the new omega_dot; theta_dot from theta_ddot, then theta from the new
theta_dot. The handlebar stops at +-80 degrees (1.3963 rad, their limit); ours: hitting
the stop also stops its rate (zero), so the rate cannot grow while the bar is held against
it (without this theta_dot grew past 15 rad/s in measured runs).

The bicycle falls when |omega| > pi/15 (12 degrees): reward -1 and the episode ends; every
other step rewards 0 (declared as the env's ``reward_model``). Start: upright at rest (their
start), with, ours, the tilt uniform in +-0.01 rad, so that the deterministic variant is not
balanced by doing nothing. ``max_steps`` (default 0: none) ends an episode as truncated.

Feature ranges, measured over 600,000 episodes of random policies holding each action for
1 to 80 steps, with both action sets: omega_dot stayed within +-2.6 rad/s and theta_dot
within +-9.7 rad/s; ours, both are clipped at the declared +-3 and +-12 (bounds no
measured run reached), so the falling step's tilt is within pi/15 + 0.01 x 3.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec, RewardModel

DT = 0.01
SPEED = 10.0 / 3.6
GRAVITY = 9.82
D_CM = 0.3
C = 0.66
H = 0.94
M_CYCLE = 15.0
M_TYRE = 1.7
M_RIDER = 60.0
M_TOTAL = M_CYCLE + M_RIDER
RADIUS = 0.34
WHEELBASE = 1.11
SPIN = SPEED / RADIUS  # sigma_dot
I_BIKE = 13.0 / 3.0 * M_CYCLE * H**2 + M_RIDER * (H + D_CM) ** 2
I_DC = M_TYRE * RADIUS**2
I_DV = 1.5 * M_TYRE * RADIUS**2
I_DL = 0.5 * M_TYRE * RADIUS**2

TORQUE = 2.0
SHIFT = 0.02
SHIFT_NOISE = 0.02  # half-width of the uniform noise on d
HANDLEBAR_LIMIT = 1.3963  # 80 degrees
FALLEN = math.pi / 15
OMEGA_DOT_LIMIT = 3.0
THETA_DOT_LIMIT = 12.0
OMEGA_RANGE = FALLEN + DT * OMEGA_DOT_LIMIT
START_TILT = 0.01

# (T, d) per action
FIVE_ACTIONS = ((0.0, 0.0), (-TORQUE, 0.0), (TORQUE, 0.0), (0.0, -SHIFT), (0.0, SHIFT))
FIVE_NAMES = ("none", "turn_neg", "turn_pos", "lean_neg", "lean_pos")
NINE_ACTIONS = tuple((t, d) for t in (-TORQUE, 0.0, TORQUE) for d in (-SHIFT, 0.0, SHIFT))
NINE_NAMES = tuple(f"T{t:+g}_d{d:+g}" for t, d in NINE_ACTIONS)

REWARD_MODEL = RewardModel(reward="where(abs(y[0]) > pi / 15, -1, 0)",
                           terminal="abs(y[0]) > pi / 15")

State = tuple[float, float, float, float]


def accelerations(state: State, torque: float, shift: float) -> tuple[float, float]:
    """(omega_ddot, theta_ddot) under handlebar torque ``torque`` and weight shift
    ``shift`` (noise included)."""
    omega, omega_dot, theta, theta_dot = state
    tan = math.tan(theta)
    inv_rf = abs(math.sin(theta)) / WHEELBASE
    inv_rb = abs(tan) / WHEELBASE
    inv_rcm = abs(tan) / math.sqrt((WHEELBASE - C) ** 2 * tan * tan + WHEELBASE**2)
    phi = omega + math.atan(shift / H)
    sign = (theta > 0) - (theta < 0)
    omega_ddot = (M_TOTAL * H * GRAVITY * math.sin(phi) - math.cos(phi) * (
        I_DC * SPIN * theta_dot
        + sign * SPEED**2 * (M_TYRE * RADIUS * (inv_rf + inv_rb) + M_TOTAL * H * inv_rcm))
    ) / I_BIKE
    theta_ddot = (torque - I_DV * SPIN * omega_dot) / I_DL
    return omega_ddot, theta_ddot


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def euler_step(state: State, torque: float, shift: float) -> State:
    """One Euler step of length DT, with the handlebar's stop and the rate clips."""
    omega, omega_dot, theta, theta_dot = state
    omega_ddot, theta_ddot = accelerations(state, torque, shift)
    omega_dot = _clip(omega_dot + DT * omega_ddot, OMEGA_DOT_LIMIT)
    omega = omega + DT * omega_dot
    theta_dot = _clip(theta_dot + DT * theta_ddot, THETA_DOT_LIMIT)
    theta = theta + DT * theta_dot
    if abs(theta) > HANDLEBAR_LIMIT:
        theta, theta_dot = math.copysign(HANDLEBAR_LIMIT, theta), 0.0
    return omega, omega_dot, theta, theta_dot


def fallen(omega: float) -> bool:
    return abs(omega) > FALLEN


def _fallen_problem(values: np.ndarray) -> str | None:
    return "the bicycle has already fallen" if fallen(float(values[0])) else None


class Bicycle(BuiltinEnv):
    """Bicycle balancing; see the module docstring."""

    def __init__(self, stochastic: bool = True, all_actions: bool = False,
                 max_steps: int = 0, seed: int | None = None) -> None:
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: no cap), got {max_steps}")
        self.stochastic = bool(stochastic)
        self.max_steps = int(max_steps)
        self.actions = NINE_ACTIONS if all_actions else FIVE_ACTIONS
        spec = EnvSpec(
            name="bicycle",
            num_actions=len(self.actions),
            action_names=NINE_NAMES if all_actions else FIVE_NAMES,
            features=(
                FeatureSpec(name="omega", min=-OMEGA_RANGE, max=OMEGA_RANGE, discrete=False),
                FeatureSpec(name="omega_dot", min=-OMEGA_DOT_LIMIT, max=OMEGA_DOT_LIMIT,
                            discrete=False),
                FeatureSpec(name="theta", min=-HANDLEBAR_LIMIT, max=HANDLEBAR_LIMIT,
                            discrete=False),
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
        self._state: State = (0.0, 0.0, 0.0, 0.0)

    def _obs(self) -> np.ndarray:
        return np.array(self._state, dtype=np.float64)

    def set_state(self, state: Any) -> None:
        """Put the bicycle in a state where it has not fallen (for tests and model checks)."""
        values = self._checked_state(state, problem_of=_fallen_problem)
        self._state = (float(values[0]), float(values[1]), float(values[2]),
                       float(values[3]))
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        self.set_state([self._rng.uniform(-START_TILT, START_TILT), 0.0, 0.0, 0.0])
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        torque, shift = self.actions[a]
        if self.stochastic:
            shift += float(self._rng.uniform(-SHIFT_NOISE, SHIFT_NOISE))
        self._state = euler_step(self._state, torque, shift)
        self._done = fallen(self._state[0])
        truncated = self._time_up(self.max_steps) and not self._done
        return self._obs(), -1.0 if self._done else 0.0, self._done, truncated, {}
