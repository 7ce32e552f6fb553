"""Car velocity control: the thesis's autonomous vehicle, simulated at 10 Hz.

State ``[target_vel, vel, throttle_target, brake_target]``: target velocity 0..12 m/s
(integer), current velocity 0..12 m/s (continuous), throttle target 0..0.4 and brake target
0..1 (multiples of 0.1; marked continuous because they are not integers, so planners bin
them rather than round them). Actions: 0 nothing, 1 throttle +0.1, 2 throttle -0.1 (both
set the brake target to 0), 3 brake +0.1, 4 brake -0.1 (both set the throttle target to 0).

One step (0.1 s), in the reference simulation's order: the pedals move towards the targets
the earlier actions set; the velocity follows the pedals,
    dv/dt = 9.81 throttle - 9.81 brake + idle - rolling - 0.01 v^2,
with rolling resistance 0.01 x 9.81 and the engine's idle push idle = rolling + 0.01 x 3.1^2
(so an idle car settles at 3.1 m/s), and v is clipped to [0, 12]; then this step's action
changes the targets. Reward -10 |v - v_target| for the velocity the car had when the agent
acted (the reference's choice: the reward is a function of the state acted in). Without lag
each pedal reaches its target within the step. ``lag``: the brake pedal is driven by a slow
motor, a second-order lag (rate command 3 (target - position) per second, tracked with a
time constant of 1/3 s); its true position and speed are hidden, so the observed task has
actuator delay. The throttle never lags.

The car never terminates; episodes are the env service's cap (100 steps in the reference).
Start: with ``random_targets`` (the default, as the reference) target and velocity are
uniform integers 0..11; otherwise the thesis's fixed task, 2 -> 7 m/s. The throttle target
starts uniform in {0, 0.1, ..., 0.4}, the brake target at 0, and the pedals at their
targets.

The simulation has no noise, so ``deterministic`` changes nothing here; the spec reports
the task stochastic exactly when ``lag`` hides part of the state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

NOTHING, THROTTLE_UP, THROTTLE_DOWN, BRAKE_UP, BRAKE_DOWN = range(5)
ACTION_NAMES = ("nothing", "throttle_up", "throttle_down", "brake_up", "brake_down")
HZ = 10.0
V_MAX = 12.0
THROTTLE_TENTHS = 4  # throttle target 0..0.4
BRAKE_TENTHS = 10  # brake target 0..1.0
G = 9.81
DRAG = 0.01
ROLLING = 0.01 * G
IDLE = ROLLING + DRAG * 3.1 * 3.1
BRAKE_GAIN = 3.0  # brake motor's rate command per unit of position error, 1/s
BRAKE_TRACK = 3.0  # how fast the motor's speed follows its command, 1/s
REWARD_SCALE = -10.0
FIXED_TASK = (7, 2)  # (target, start velocity) without random targets


def _target_problem(values: np.ndarray) -> str | None:
    """Why a state that fits the spec's ranges is still not one the car can be in."""
    tenths = values[2:] * 10
    if not np.allclose(np.round(tenths), tenths, atol=1e-6):
        return "throttle and brake targets must be multiples of 0.1"
    if values[0] != round(values[0]):
        return "target velocity must be an integer"
    return None


class CarVelocity(BuiltinEnv):
    """Velocity control of the simulated car; see the module docstring."""

    def __init__(self, random_targets: bool = True, lag: bool = False,
                 seed: int | None = None) -> None:
        self.random_targets = bool(random_targets)
        self.lag = bool(lag)
        spec = EnvSpec(
            name="carvel",
            num_actions=5,
            action_names=ACTION_NAMES,
            features=(
                FeatureSpec(name="target_vel", min=0, max=V_MAX),
                # The thesis's planner bins for the car: velocity in 48, the pedals in
                # 4 and 10.
                FeatureSpec(name="vel", min=0, max=V_MAX, discrete=False, bins=48),
                FeatureSpec(name="throttle_target", min=0, max=THROTTLE_TENTHS / 10,
                            discrete=False, bins=4),
                FeatureSpec(name="brake_target", min=0, max=BRAKE_TENTHS / 10,
                            discrete=False, bins=10),
            ),
            reward_min=REWARD_SCALE * V_MAX,
            reward_max=0.0,
            reward_continuous=True,
            stochastic=self.lag,
            episodic=True,
        )
        super().__init__(spec, seed)
        self._target = 0.0
        self._vel = 0.0
        # Targets in tenths, so 0.1 steps never drift; the pedals' true positions.
        self._throttle_t = self._brake_t = 0
        self._throttle = self._brake = self._brake_speed = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self._target, self._vel, self._throttle_t / 10, self._brake_t / 10])

    def hidden_state(self) -> dict[str, float]:
        """The true pedal positions and the brake motor's speed (not observed)."""
        return {"throttle": self._throttle, "brake": self._brake,
                "brake_speed": self._brake_speed}

    def set_state(self, state: Any) -> None:
        """Put the car in ``state`` with its pedals at their targets and at rest."""
        values = self._checked_state(state, problem_of=_target_problem)
        tenths = np.round(values[2:] * 10)
        self._target, self._vel = float(values[0]), float(values[1])
        self._throttle_t, self._brake_t = int(tenths[0]), int(tenths[1])
        self._throttle, self._brake = self._throttle_t / 10, self._brake_t / 10
        self._brake_speed = 0.0
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        rng = self._rng
        if self.random_targets:
            target, vel = int(rng.integers(0, 12)), int(rng.integers(0, 12))
        else:
            target, vel = FIXED_TASK
        throttle = int(rng.integers(0, THROTTLE_TENTHS + 1))
        self.set_state([target, vel, throttle / 10, 0.0])
        return self._obs(), {}

    def seed_experiences(self) -> list[Transition]:
        """The reference's 25 random hints: from a random velocity (0..11, real-valued)
        with either a random throttle or a random brake, one step of each action in turn,
        the pedals at rest on their targets. Drawn from the env's seed."""
        rng = self._hint_rng()
        twin = CarVelocity(random_targets=self.random_targets, lag=self.lag)
        hints = []
        for i in range(25):
            target = (float(rng.integers(0, 12)) if self.random_targets
                      else float(FIXED_TASK[0]))
            vel = float(rng.uniform(0.0, 11.0))
            throttle = brake = 0
            if rng.random() < 0.5:
                throttle = int(rng.integers(0, THROTTLE_TENTHS + 1))
            else:
                brake = int(rng.integers(0, BRAKE_TENTHS))
            s = np.array([target, vel, throttle / 10, brake / 10])
            twin.set_state(s)
            action = i % 5
            s2, reward, terminal, _, _ = twin.step(action)
            hints.append(Transition(s, action, reward, s2, terminal))
        return hints

    def _move_pedals(self) -> None:
        brake_target = self._brake_t / 10
        if self.lag:
            step = self._brake_speed / HZ  # position moves with the motor's current speed
            command = BRAKE_GAIN * (brake_target - self._brake)
            self._brake_speed += (command - self._brake_speed) * BRAKE_TRACK / HZ
            self._brake += step
        else:
            self._brake = brake_target
        self._brake = min(max(self._brake, 0.0), 1.0)
        self._throttle = self._throttle_t / 10

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        reward = REWARD_SCALE * abs(self._vel - self._target)
        self._move_pedals()
        accel = (IDLE + G * self._throttle - G * self._brake - ROLLING
                 - DRAG * self._vel * self._vel)
        self._vel = min(max(self._vel + accel / HZ, 0.0), V_MAX)
        if a in (THROTTLE_UP, THROTTLE_DOWN):
            self._brake_t = 0
            self._throttle_t = min(max(self._throttle_t + (1 if a == THROTTLE_UP else -1), 0),
                                   THROTTLE_TENTHS)
        elif a in (BRAKE_UP, BRAKE_DOWN):
            self._throttle_t = 0
            self._brake_t = min(max(self._brake_t + (1 if a == BRAKE_UP else -1), 0),
                                BRAKE_TENTHS)
        return self._obs(), reward, False, False, {}
