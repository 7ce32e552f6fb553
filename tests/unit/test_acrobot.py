"""The Acrobot: Sutton & Barto's equations and four Euler substeps against a hand
computation, the wrap and the clips, the goal, seeding, and the declared reward model
against the real rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.acrobot import Acrobot
from services.env.registry import make_env
from tests.unit.reward_model_check import assert_reward_model_matches, steps_from


def hand_accel(t1: float, t2: float, d1_: float, d2_: float, tau: float
               ) -> tuple[float, float]:
    """Sutton & Barto's equations written out with m 1, l 1, lc 0.5, I 1, g 9.8."""
    d1 = 0.25 + (1 + 0.25 + 2 * 0.5 * math.cos(t2)) + 2
    d2 = (0.25 + 0.5 * math.cos(t2)) + 1
    phi2 = 0.5 * 9.8 * math.cos(t1 + t2 - math.pi / 2)
    phi1 = (-0.5 * d2_**2 * math.sin(t2) - 2 * 0.5 * d2_ * d1_ * math.sin(t2)
            + 1.5 * 9.8 * math.cos(t1 - math.pi / 2) + phi2)
    a2 = (tau + d2 / d1 * phi1 - 0.5 * d1_**2 * math.sin(t2) - phi2) / (0.25 + 1 - d2**2 / d1)
    return -(d2 * a2 + phi1) / d1, a2


def hand_step(s: list[float], tau: float) -> list[float]:
    t1, t2, v1, v2 = s
    for _ in range(4):
        a1, a2 = hand_accel(t1, t2, v1, v2, tau)
        v1 = min(max(v1 + 0.05 * a1, -4 * math.pi), 4 * math.pi)
        v2 = min(max(v2 + 0.05 * a2, -9 * math.pi), 9 * math.pi)
        t1, t2 = t1 + 0.05 * v1, t2 + 0.05 * v2
    return [(t1 + math.pi) % (2 * math.pi) - math.pi, (t2 + math.pi) % (2 * math.pi) - math.pi,
            v1, v2]


def test_spec() -> None:
    spec = Acrobot(seed=0).spec
    assert spec.num_actions == 3
    assert [(f.name, f.min, f.max) for f in spec.features] == [
        ("theta1", -math.pi, math.pi), ("theta2", -math.pi, math.pi),
        ("theta1_dot", -4 * math.pi, 4 * math.pi), ("theta2_dot", -9 * math.pi, 9 * math.pi)]
    assert not any(f.discrete for f in spec.features)
    assert (spec.reward_min, spec.reward_max) == (-1, 0) and not spec.stochastic
    assert spec.reward_model is not None


def test_first_substep_from_rest_by_hand() -> None:
    # hanging at rest, tau +1: d1 = 4.5, d2 = 1.75, phi1 = phi2 = 0, so
    # t2_ddot = 1 / (1.25 - 1.75^2 / 4.5) = 1.7561 and t1_ddot = -1.75 t2_ddot / 4.5
    assert hand_accel(0, 0, 0, 0, 1.0) == pytest.approx((-0.6829268, 1.7560976), abs=1e-6)
    env = Acrobot(seed=0)
    env.set_state([0, 0, 0, 0])
    s2, r, term, trunc, _ = env.step(2)
    assert s2.tolist() == pytest.approx(hand_step([0, 0, 0, 0], 1.0), abs=1e-12)
    assert s2[3] == pytest.approx(4 * 0.05 * 1.7561, rel=0.05)  # about four substeps' worth
    assert (r, term, trunc) == (-1.0, False, False)
    env.set_state([0, 0, 0, 0])
    assert np.abs(env.step(1)[0]).max() < 1e-12  # at rest hanging down nothing moves


@pytest.mark.parametrize("action", [0, 1, 2])
@pytest.mark.parametrize("state", [[0.3, -0.2, 0.5, 1.0], [-2.0, 1.5, -3.0, 6.0],
                                   [1.0, 2.8, 2.0, 20.0], [3.0, 3.1, 4.0, -1.0]])
def test_step_by_hand(action: int, state: list[float]) -> None:
    env = Acrobot(seed=0)
    env.set_state(state)
    s2, *_ = env.step(action)
    assert s2.tolist() == pytest.approx(hand_step(state, action - 1.0), abs=1e-12)


def test_angles_wrap_and_rates_clip() -> None:
    env = Acrobot(seed=0)
    env.set_state([3.0, 3.0, 4.0, 0.0])  # the first link past straight up, the second folded
    s2, *_ = env.step(1)
    assert -math.pi <= s2[0] < 0  # 3 + ~0.8 wrapped round to the negative side
    env.set_state([0.0, 0.0, 0.0, 9 * math.pi])
    s2, *_ = env.step(2)
    assert abs(s2[3]) <= 9 * math.pi


def tip(t1: float, t2: float) -> float:
    return -math.cos(t1) - math.cos(t1 + t2)


def test_the_goal_ends_the_episode_with_zero() -> None:
    env = Acrobot(seed=0)
    state = [math.pi / 2, 0.5, 3.0, 0.0]
    assert tip(state[0], state[1]) < 1
    env.set_state(state)
    s2, r, term, trunc, _ = env.step(1)
    assert tip(s2[0], s2[1]) > 1 and (r, term, trunc) == (0.0, True, False)
    with pytest.raises(RuntimeError, match="after the episode terminated"):
        env.step(1)
    with pytest.raises(ValueError, match="tip is already up"):
        env.set_state([math.pi, 0.0, 0.0, 0.0])


def test_start_seeding_and_determinism() -> None:
    a, b = Acrobot(seed=7), Acrobot(seed=7)
    starts = [a.reset()[0] for _ in range(100)]
    assert all(np.array_equal(s, b.reset()[0]) for s in starts)
    assert np.abs(starts).max() <= 0.1 and np.abs(starts).max() > 0.09
    assert not np.array_equal(Acrobot(seed=8).reset()[0], starts[0])
    assert np.array_equal(a.reset(seed=3)[0], Acrobot(seed=3).reset()[0])
    outcomes = set()
    for _ in range(20):
        a.set_state([0.3, -0.2, 0.5, 1.0])
        outcomes.add(tuple(a.step(0)[0]))
    assert len(outcomes) == 1  # no noise
    assert make_env("acrobot", {"deterministic": "true"}, seed=0).spec == a.spec


def test_max_steps_truncates() -> None:
    env = make_env("acrobot", {"max_steps": "3"}, seed=0)
    env.reset()
    assert [env.step(1)[3] for _ in range(3)] == [False, False, True]
    assert Acrobot(seed=0).max_steps == 0


def test_reward_model_matches_the_real_rewards() -> None:
    env = Acrobot(seed=2)
    rng = np.random.default_rng(1)
    lows, highs = env.spec.lows, env.spec.highs
    starts = [s for s in (rng.uniform(lows, highs) for _ in range(6000))
              if tip(s[0], s[1]) <= 1][:4000]
    steps = steps_from(env, starts, seed=1)
    assert len(starts) == 4000 and 100 < steps["end"].sum() < 3900
    assert_reward_model_matches(env, steps)
