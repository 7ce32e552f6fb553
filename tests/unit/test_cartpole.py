"""Cart-Pole: the Euler step against a hand computation, terminal conditions, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.cartpole import CartPole


def within(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


def hand_step(x: float, xd: float, th: float, thd: float, f: float) -> list[float]:
    """Barto, Sutton & Anderson's equations written out again, constants from the spec."""
    g, mc, mp, half, dt = 9.8, 1.0, 0.1, 0.5, 0.02
    m = mc + mp
    temp = (f + mp * half * thd**2 * math.sin(th)) / m
    thdd = (g * math.sin(th) - math.cos(th) * temp) / (
        half * (4 / 3 - mp * math.cos(th) ** 2 / m))
    xdd = temp - mp * half * thdd * math.cos(th) / m
    return [x + dt * xd, xd + dt * xdd, th + dt * thd, thd + dt * thdd]


def det() -> CartPole:
    return CartPole(stochastic=False, seed=0)


def test_spec() -> None:
    spec = CartPole(seed=0).spec
    assert spec.num_actions == 2
    assert [f.name for f in spec.features] == ["x", "x_dot", "theta", "theta_dot"]
    assert not any(f.discrete for f in spec.features)
    bounds = [(f.min, f.max) for f in spec.features]
    assert bounds[0] == (-2.5, 2.5) and bounds[1] == (-3, 3)
    assert bounds[3] == pytest.approx((-math.pi, math.pi))
    # theta's range holds the terminal states: 12 degrees plus one step at full speed.
    assert bounds[2][1] == pytest.approx(math.radians(12) + 0.02 * math.pi)
    assert (spec.reward_min, spec.reward_max) == (0, 1)
    assert spec.stochastic and spec.episodic and not det().spec.stochastic


def test_euler_step_from_rest_by_hand() -> None:
    # From rest, +10 N: temp = 10/1.1, theta_dd = -temp / (0.5 (4/3 - 0.1/1.1)),
    # x_dd = temp - 0.05 theta_dd / 1.1.
    temp = 10 / 1.1
    thdd = -temp / (0.5 * (4 / 3 - 0.1 / 1.1))
    xdd = temp - 0.05 * thdd / 1.1
    assert thdd == pytest.approx(-14.6341, abs=1e-4) and xdd == pytest.approx(9.7561, abs=1e-4)
    env = det()
    env.set_state([0, 0, 0, 0])
    s2, r, term, trunc, _ = env.step(1)
    assert s2 == pytest.approx([0.0, 0.02 * xdd, 0.0, 0.02 * thdd], abs=1e-12)
    assert r == 1.0 and not term and not trunc
    env.set_state([0, 0, 0, 0])
    assert env.step(0)[0] == pytest.approx([0.0, -0.02 * xdd, 0.0, -0.02 * thdd], abs=1e-12)


@pytest.mark.parametrize("state", [(0.3, -0.4, 0.05, 0.3), (-1.0, 1.2, -0.15, -1.0),
                                   (2.0, 0.5, 0.1, 2.0)])
@pytest.mark.parametrize("action", [0, 1])
def test_euler_step_matches_hand_computation(state: tuple[float, ...], action: int) -> None:
    env = det()
    env.set_state(list(state))
    s2, *_ = env.step(action)
    assert s2 == pytest.approx(hand_step(*state, 10.0 if action else -10.0), abs=1e-12)


def test_velocity_clips() -> None:
    env = det()
    env.set_state([0, 2.99, 0, 0])
    s2, *_ = env.step(1)
    assert s2[1] == 3.0
    env.set_state([0, 0, 0.2, -3.1])
    s2, *_ = env.step(1)  # +10 N and a falling pole push theta_dot below -pi
    assert s2[3] == pytest.approx(-math.pi)


@pytest.mark.parametrize(("state", "action"), [([2.39, 1.0, 0, 0], 1), ([-2.38, -1.5, 0, 0], 0),
                                               ([0, 0, 0.2, 1.0], 0), ([0, 0, -0.2, -1.0], 1)])
def test_terminal_conditions(state: list[float], action: int) -> None:
    env = det()
    env.set_state(state)
    s2, r, term, trunc, _ = env.step(action)
    assert term and not trunc and r == 0.0
    assert abs(s2[0]) > 2.4 or abs(s2[2]) > math.radians(12)
    assert env.spec.state_problem(s2) is None
    with pytest.raises(RuntimeError):
        env.step(0)


def test_just_inside_the_limits_continues() -> None:
    env = det()
    env.set_state([2.39, 0.4, 0, 0])
    s2, r, term, _, _ = env.step(0)
    assert s2[0] == pytest.approx(2.398) and r == 1.0 and not term
    env.set_state([0, 0, 0.2, 0.4])
    s2, r, term, _, _ = env.step(1)
    assert s2[2] == pytest.approx(0.208) and not term


def test_force_noise_uniform_5n() -> None:
    env = CartPole(seed=3)
    n = 4000
    # From rest x_dot' is linear in the force: x_dot' = 0.02 * k * F.
    k = hand_step(0, 0, 0, 0, 1.0)[1]
    forces = []
    for _ in range(n):
        env.set_state([0, 0, 0, 0])
        forces.append(env.step(1)[0][1] / k)
    f = np.array(forces)
    assert f.min() >= 5 - 1e-9 and f.max() <= 15 + 1e-9
    assert f.min() < 5.1 and f.max() > 14.9
    assert within(int((f < 10).sum()), n, 0.5)
    assert within(int((np.abs(f - 10) < 2.5).sum()), n, 0.5)


def test_start_distribution() -> None:
    env = CartPole(seed=1)
    starts = np.array([env.reset()[0] for _ in range(2000)])
    for i, half in enumerate((0.5, 0.5, 0.0625, 0.0625)):
        assert np.all(np.abs(starts[:, i]) <= half)
        assert starts[:, i].min() < -0.95 * half and starts[:, i].max() > 0.95 * half


def test_random_episodes_stay_in_spec() -> None:
    env = CartPole(seed=5)
    rng = np.random.default_rng(0)
    env.reset()
    episodes = 0
    for _ in range(5000):
        s, r, term, _, _ = env.step(int(rng.integers(2)))
        assert env.spec.state_problem(s) is None
        if term:
            episodes += 1
            env.reset()
    assert episodes > 50  # random pushes drop the pole within tens of steps


def test_set_state_rejects_failed_states() -> None:
    env = det()
    for bad in ([2.45, 0, 0, 0], [0, 0, 0.25, 0], [0, 3.5, 0, 0], [0, 0, 0]):
        with pytest.raises(ValueError):
            env.set_state(bad)
