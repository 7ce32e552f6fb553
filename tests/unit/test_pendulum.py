"""The inverted pendulum: its RK4 step against a hand computation, the fall, the noise, the
seeding, the time limit, and the declared reward model against the real rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.pendulum import Pendulum
from services.env.registry import make_env


def hand_accel(th: float, thd: float, u: float) -> float:
    """Lagoudakis & Parr's equation written out again with g 9.8, m 2, M 8, l 0.5."""
    alpha = 1 / (2 + 8)
    return ((9.8 * math.sin(th) - alpha * 2 * 0.5 * thd**2 * math.sin(2 * th) / 2
             - alpha * math.cos(th) * u)
            / (4 * 0.5 / 3 - alpha * 2 * 0.5 * math.cos(th) ** 2))


def hand_rk4(th: float, thd: float, u: float, dt: float = 0.1) -> tuple[float, float]:
    a1, v1 = hand_accel(th, thd, u), thd
    v2 = thd + dt / 2 * a1
    a2 = hand_accel(th + dt / 2 * v1, v2, u)
    v3 = thd + dt / 2 * a2
    a3 = hand_accel(th + dt / 2 * v2, v3, u)
    v4 = thd + dt * a3
    a4 = hand_accel(th + dt * v3, v4, u)
    return (th + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4),
            thd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4))


def det(**kw: int) -> Pendulum:
    return Pendulum(stochastic=False, seed=0, **kw)


def test_spec() -> None:
    spec = Pendulum(seed=0).spec
    assert spec.num_actions == 3 and spec.action_names == ("push_left", "none", "push_right")
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("theta", -2.5, 2.5, False), ("theta_dot", -10.0, 10.0, False)]
    assert (spec.reward_min, spec.reward_max) == (-1, 0)
    assert spec.stochastic and spec.episodic and not det().spec.stochastic
    assert spec.reward_model is not None


def test_acceleration_by_hand_at_upright() -> None:
    # upright at rest, +50 N: theta_ddot = -0.1 * 50 / (2/3 - 0.1) = -5 / 0.5666...
    env = det()
    env.set_state([0.0, 0.0])
    s2, r, term, trunc, _ = env.step(2)
    assert hand_accel(0.0, 0.0, 50.0) == pytest.approx(-8.823529411764707, abs=1e-12)
    assert s2.tolist() == pytest.approx(list(hand_rk4(0.0, 0.0, 50.0)), abs=1e-12)
    # once the pole leans, gravity adds to the push: faster than 0.1 s at -8.82
    assert s2[1] < 0.1 * -8.823529 and s2[0] < 0
    assert (r, term, trunc) == (0.0, False, False)
    env.set_state([0.0, 0.0])
    assert env.step(1)[0].tolist() == [0.0, 0.0]  # balanced exactly, nothing moves


@pytest.mark.parametrize("action", [0, 1, 2])
@pytest.mark.parametrize(("th", "thd"), [(0.2, -0.5), (-1.0, 2.0), (1.3, 0.1), (0.05, 3.0)])
def test_rk4_step_by_hand(action: int, th: float, thd: float) -> None:
    env = det()
    env.set_state([th, thd])
    s2, *_ = env.step(action)
    assert s2.tolist() == pytest.approx(list(hand_rk4(th, thd, (-50.0, 0.0, 50.0)[action])),
                                        abs=1e-12)


def test_the_fall_ends_the_episode_with_minus_one() -> None:
    env = det()
    env.set_state([1.5, 2.0])
    s2, r, term, trunc, _ = env.step(1)
    assert s2[0] > math.pi / 2 and (r, term, trunc) == (-1.0, True, False)
    with pytest.raises(RuntimeError, match="after the episode terminated"):
        env.step(1)
    with pytest.raises(ValueError, match="already fallen"):
        env.set_state([1.6, 0.0])


def test_noise_moves_the_force_within_ten_newtons() -> None:
    env = Pendulum(seed=4)
    lo, hi = hand_rk4(0.3, 0.0, 40.0)[1], hand_rk4(0.3, 0.0, 60.0)[1]
    seen = []
    for _ in range(300):
        env.set_state([0.3, 0.0])
        seen.append(env.step(2)[0][1])
    # theta_dot falls with the force: 60 N gives the lowest
    assert all(hi - 1e-12 <= v <= lo + 1e-12 for v in seen)
    assert min(seen) < hi + 0.1 * (lo - hi) and max(seen) > lo - 0.1 * (lo - hi)
    assert len(set(seen)) == 300


def test_start_and_seeding() -> None:
    a, b = Pendulum(seed=7), Pendulum(seed=7)
    starts = [a.reset()[0] for _ in range(200)]
    assert all(np.array_equal(s, b.reset()[0]) for s in starts)
    assert np.abs(starts).max() <= 0.1 and np.abs(starts).max() > 0.09
    assert not np.array_equal(Pendulum(seed=8).reset()[0], starts[0])
    assert np.array_equal(a.reset(seed=3)[0], Pendulum(seed=3).reset()[0])
    path_a = [a.step(2)[0] for _ in range(3)]
    b.reset(seed=3)
    assert all(np.array_equal(p, b.step(2)[0]) for p in path_a)  # noise seeded too


def test_max_steps_truncates() -> None:
    env = det(max_steps=5)
    env.set_state([0.0, 0.0])
    ends = [env.step(1)[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]
    assert Pendulum(seed=0).max_steps == 3000
    assert make_env("pendulum", {"max_steps": "7"}, seed=0).max_steps == 7  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="max_steps"):
        Pendulum(max_steps=-1)


def sampled_transitions(env: Pendulum, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Transitions from random states (many near the edge) and from whole episodes."""
    rng = np.random.default_rng(seed)
    xs, acts, ys, rewards, ends = [], [], [], [], []
    for k in range(n):
        if k % 2:
            s = np.array([rng.uniform(-math.pi / 2, math.pi / 2), rng.uniform(-7, 7)])
            env.set_state(s)
        else:
            s, _ = env.reset()
        a = int(rng.integers(3))
        s2, r, term, _, _ = env.step(a)
        for v, store in ((s, xs), (a, acts), (s2, ys), (r, rewards), (term, ends)):
            store.append(v)
    return tuple(np.array(v) for v in (xs, acts, ys, rewards, ends))


def test_reward_model_matches_the_real_rewards() -> None:
    env = Pendulum(seed=2)
    x, a, y, rewards, ends = sampled_transitions(env, 4000, seed=1)
    assert env.spec.reward_model is not None
    reward, terminal = env.spec.reward_model.evaluate(x, a, y)
    assert 100 < ends.sum() < 3900  # both kinds are sampled
    assert np.array_equal(reward, rewards) and np.array_equal(terminal, ends.astype(float))


def test_random_play_stays_inside_the_clips() -> None:
    env = Pendulum(seed=5)
    rng = np.random.default_rng(0)
    top = np.zeros(2)
    for _ in range(300):
        env.reset()
        a, done, k = 0, False, 0
        while not done:
            a = int(rng.integers(3)) if k % 4 == 0 else a
            s, _, done, _, _ = env.step(a)
            top, k = np.maximum(top, np.abs(s)), k + 1
    assert top[0] > math.pi / 2 and top[0] < 2.5 and top[1] < 10.0


def test_binned_pendulum_drops_the_reward_model() -> None:
    assert make_env("pendulum", {"bins": "10"}, seed=0).spec.reward_model is None
