"""Mountain Car dynamics against docs/algorithms.md (and Sutton & Barto's update order)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.mountaincar import MountainCar
from services.env.registry import make_env
from tests.unit.reward_model_check import assert_reward_model_matches, steps_from


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def det(delay: int = 0, seed: int = 0) -> MountainCar:
    return MountainCar(stochastic=False, delay=delay, seed=seed)


def test_spec() -> None:
    spec = MountainCar(seed=0).spec
    assert spec.num_actions == 3
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("position", -1.2, 0.6, False), ("velocity", -0.07, 0.07, False)]
    assert (spec.reward_min, spec.reward_max) == (-1, 0)
    assert spec.stochastic and spec.episodic
    assert not det().spec.stochastic
    assert det(delay=2).spec.stochastic  # hidden pushes make the observed task noisy


@pytest.mark.parametrize("action", [0, 1, 2])
@pytest.mark.parametrize(("p", "v"), [(-0.5, 0.0), (0.2, 0.03), (-1.0, -0.02), (0.4, -0.05)])
def test_update_by_hand(action: int, p: float, v: float) -> None:
    env = det()
    env.set_state([p, v])
    s2, r, term, trunc, _ = env.step(action)
    v2 = v + 0.001 * (action - 1) - 0.0025 * math.cos(3 * p)
    p2 = p + v2
    assert s2[1] == pytest.approx(v2, abs=1e-12)
    assert s2[0] == pytest.approx(p2, abs=1e-12)
    assert r == -1.0 and not term and not trunc


def test_velocity_clipped() -> None:
    env = det()
    env.set_state([-0.5, 0.07])
    s2, *_ = env.step(2)
    assert s2[1] == 0.07 and s2[0] == pytest.approx(-0.43)
    env.set_state([-0.5, -0.07])
    s2, *_ = env.step(0)
    assert s2[1] == -0.07


def test_left_wall_zeroes_velocity() -> None:
    env = det()
    env.set_state([-1.18, -0.05])
    s2, r, term, _, _ = env.step(0)
    assert s2.tolist() == [-1.2, 0.0] and r == -1.0 and not term
    s3, *_ = env.step(2)  # from rest at the wall the car can leave again
    assert s3[0] > -1.2 and s3[1] > 0


def test_goal() -> None:
    env = det()
    env.set_state([0.58, 0.03])
    s2, r, term, trunc, _ = env.step(2)
    assert term and not trunc and r == 0.0 and s2[0] == 0.6
    with pytest.raises(RuntimeError):
        env.step(1)
    env.set_state([0.5, 0.01])
    s2, r, term, _, _ = env.step(2)
    assert s2[0] < 0.6 and r == -1.0 and not term


def test_push_noise_uniform_half() -> None:
    env = MountainCar(seed=4)
    n = 4000
    noise = []
    for _ in range(n):
        env.set_state([-0.5, 0.0])
        s2, *_ = env.step(2)
        push = (s2[1] + 0.0025 * math.cos(-1.5)) / 0.001
        noise.append(push - 1.0)
    u = np.array(noise)
    assert u.min() >= -0.5 - 1e-9 and u.max() <= 0.5 + 1e-9
    assert u.min() < -0.49 and u.max() > 0.49
    assert within(int((u < 0).sum()), n, 0.5)
    assert within(int((np.abs(u) < 0.25).sum()), n, 0.5)


def test_start_covers_the_space() -> None:
    env = MountainCar(seed=1)
    starts = np.array([env.reset()[0] for _ in range(3000)])
    assert starts[:, 0].min() < -1.15 and starts[:, 0].max() > 0.55
    assert starts[:, 1].min() < -0.067 and starts[:, 1].max() > 0.067
    assert all(env.spec.state_problem(s) is None for s in starts)
    assert np.all(starts[:, 0] < 0.6)


@pytest.mark.parametrize("delay", [1, 2, 4])
def test_delay_observes_d_steps_ago(delay: int) -> None:
    plain, late = det(seed=9), det(delay=delay, seed=9)
    s_plain, _ = plain.reset()
    s_late, info = late.reset()
    assert np.array_equal(s_plain, s_late)
    history = [s_plain]
    rng = np.random.default_rng(delay)
    for t in range(1, 400):
        a = int(rng.integers(3))
        sp, rp, tp, _, _ = plain.step(a)
        sl, rl, tl, _, info = late.step(a)
        history.append(sp)
        assert np.array_equal(sl, history[max(t - delay, 0)])
        assert np.array_equal(info["true_state"], sp)
        # The car is not delayed: reward and termination follow the true state.
        assert (rp, tp) == (rl, tl)
        if tp:
            break


def test_delay_episode_ends_when_true_car_arrives() -> None:
    env = det(delay=3)
    env.set_state([0.55, 0.06])
    s2, r, term, _, info = env.step(2)
    assert term and r == 0.0
    assert info["true_state"][0] == 0.6
    assert s2.tolist() == [0.55, 0.06]  # what was seen three steps before


def test_negative_delay_rejected() -> None:
    with pytest.raises(ValueError):
        MountainCar(delay=-1)


def test_random_walk_stays_in_spec() -> None:
    for delay in (0, 2):
        env = MountainCar(seed=2, delay=delay)
        rng = np.random.default_rng(0)
        env.reset()
        for _ in range(3000):
            s, r, term, _, _ = env.step(int(rng.integers(3)))
            assert env.spec.state_problem(s) is None and r in (-1.0, 0.0)
            if term:
                env.reset()


def test_reward_model_matches_the_real_rewards() -> None:
    env = MountainCar(seed=3)
    rng = np.random.default_rng(0)
    starts = [np.array([rng.uniform(0.4, 0.6 - 1e-9), rng.uniform(-0.07, 0.07)])
              for _ in range(3000)]
    steps = steps_from(env, starts, seed=1)
    assert 100 < steps["end"].sum() < 2900
    assert_reward_model_matches(env, steps)
    # delayed, the observed transition does not say where the car is
    assert MountainCar(delay=2, seed=0).spec.reward_model is None


def test_a_valley_start_is_at_rest_between_minus_0_6_and_minus_0_4() -> None:
    env = make_env("mountaincar", {"start": "valley"}, 3)
    for _ in range(50):
        state, _ = env.reset()
        assert -0.6 <= state[0] <= -0.4 and state[1] == 0.0
    with pytest.raises(ValueError, match="start"):
        make_env("mountaincar", {"start": "top"}, 3)
