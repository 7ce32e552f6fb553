"""Bicycle balancing: Randlov & Alstrom's Euler step against a hand computation, the
handlebar's stop, the fall, the noise on the weight shift, both action sets, seeding, and
the declared reward model against the real rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.bicycle import Bicycle
from services.env.registry import make_env

# Randlov & Alstrom's constants, written out again
V, G, H, DCM, C, L, R = 10 / 3.6, 9.82, 0.94, 0.3, 0.66, 1.11, 0.34
MC, MD, MP = 15.0, 1.7, 60.0
M = MC + MP
SIGMA_DOT = V / R
I_BIKE = 13 / 3 * MC * H**2 + MP * (H + DCM) ** 2
I_DC, I_DV, I_DL = MD * R**2, 1.5 * MD * R**2, 0.5 * MD * R**2


def hand_step(s: list[float], torque: float, d: float) -> list[float]:
    w, wd, th, thd = s
    if th == 0:
        inv_rf = inv_rb = inv_rcm = 0.0
    else:  # Randlov & Alstrom's radii, inverted
        inv_rf = 1 / (L / abs(math.sin(th)))
        inv_rb = 1 / (L / abs(math.tan(th)))
        inv_rcm = 1 / math.sqrt((L - C) ** 2 + L**2 / math.tan(th) ** 2)
    phi = w + math.atan(d / H)
    wdd = (M * H * G * math.sin(phi) - math.cos(phi) * (
        I_DC * SIGMA_DOT * thd
        + math.copysign(1, th) * (th != 0) * V**2 * (MD * R * (inv_rf + inv_rb) + M * H * inv_rcm))
    ) / I_BIKE
    thdd = (torque - I_DV * SIGMA_DOT * wd) / I_DL
    wd2 = wd + 0.01 * wdd
    thd2 = thd + 0.01 * thdd
    return [w + 0.01 * wd2, wd2, th + 0.01 * thd2, thd2]


def det(**kw: bool) -> Bicycle:
    return Bicycle(stochastic=False, seed=0, **kw)


def test_spec_and_actions() -> None:
    spec = Bicycle(seed=0).spec
    assert spec.num_actions == 5
    assert spec.action_names == ("none", "turn_neg", "turn_pos", "lean_neg", "lean_pos")
    assert [f.name for f in spec.features] == ["omega", "omega_dot", "theta", "theta_dot"]
    bounds = [(f.min, f.max) for f in spec.features]
    assert bounds[0] == pytest.approx((-(math.pi / 15 + 0.03), math.pi / 15 + 0.03))
    assert bounds[1:] == [(-3.0, 3.0), (-1.3963, 1.3963), (-12.0, 12.0)]
    assert (spec.reward_min, spec.reward_max) == (-1, 0)
    assert spec.stochastic and not det().spec.stochastic and spec.reward_model is not None
    nine = make_env("bicycle", {"all_actions": "true"}, seed=0)
    assert nine.spec.num_actions == 9
    assert nine.actions[0] == (-2.0, -0.02) and nine.actions[4] == (0.0, 0.0)  # type: ignore[attr-defined]
    assert nine.actions[8] == (2.0, 0.02)  # type: ignore[attr-defined]


def test_upright_handlebar_step_by_hand() -> None:
    # theta = 0: no turning term; leaning +0.02 m tips the bicycle at
    # M h g sin(atan(0.02 / 0.94)) / I = 692.31 x 0.021272 / 149.69
    env = det()
    env.set_state([0.0, 0.0, 0.0, 0.0])
    s2, r, term, trunc, _ = env.step(4)
    wdd = M * H * G * math.sin(math.atan(0.02 / 0.94)) / I_BIKE
    assert wdd == pytest.approx(0.09838, abs=1e-5)
    assert s2.tolist() == pytest.approx([0.0001 * wdd, 0.01 * wdd, 0.0, 0.0], abs=1e-15)
    assert (r, term, trunc) == (0.0, False, False)
    env.set_state([0.0, 0.0, 0.0, 0.0])
    assert env.step(0)[0].tolist() == [0.0, 0.0, 0.0, 0.0]  # balanced exactly, nothing moves


@pytest.mark.parametrize("action", range(5))
@pytest.mark.parametrize("state", [[0.05, 0.1, 0.2, -0.3], [-0.1, -0.5, -0.7, 2.0],
                                   [0.2, 1.0, 1.2, -5.0], [0.0, 0.3, 0.0, 1.0]])
def test_step_by_hand(action: int, state: list[float]) -> None:
    torque, d = [(0, 0), (-2, 0), (2, 0), (0, -0.02), (0, 0.02)][action]
    env = det()
    env.set_state(state)
    s2, *_ = env.step(action)
    assert s2.tolist() == pytest.approx(hand_step(state, torque, d), abs=1e-12)


def test_the_handlebar_stops_at_80_degrees() -> None:
    env = det()
    env.set_state([0.0, 0.0, 1.39, 5.0])
    s2, *_ = env.step(2)
    assert s2[2] == 1.3963 and s2[3] == 0.0
    env.set_state([0.0, 0.0, -1.39, -5.0])
    s2, *_ = env.step(1)
    assert s2[2] == -1.3963 and s2[3] == 0.0


def test_the_fall_ends_the_episode_with_minus_one() -> None:
    env = det()
    env.set_state([0.2, 1.5, 0.0, 0.0])
    s2, r, term, trunc, _ = env.step(0)
    assert s2[0] > math.pi / 15 and (r, term, trunc) == (-1.0, True, False)
    with pytest.raises(RuntimeError, match="after the episode terminated"):
        env.step(0)
    with pytest.raises(ValueError, match="already fallen"):
        env.set_state([0.22, 0.0, 0.0, 0.0])


def test_noise_shifts_the_weight_within_two_centimetres() -> None:
    env = Bicycle(seed=4)
    state = [0.05, 0.1, 0.2, -0.3]
    lo, hi = hand_step(state, 0, -0.04)[1], hand_step(state, 0, 0.0)[1]  # action 3: d -0.02
    seen = []
    for _ in range(300):
        env.set_state(state)
        s2 = env.step(3)[0]
        assert s2[3] == pytest.approx(hand_step(state, 0, -0.02)[3], abs=1e-12)  # no d in it
        seen.append(s2[1])
    assert all(lo - 1e-12 <= v <= hi + 1e-12 for v in seen)
    assert min(seen) < lo + 0.1 * (hi - lo) and max(seen) > hi - 0.1 * (hi - lo)


def test_start_and_seeding() -> None:
    a, b = Bicycle(seed=7), Bicycle(seed=7)
    starts = [a.reset()[0] for _ in range(200)]
    assert all(np.array_equal(s, b.reset()[0]) for s in starts)
    tilts = np.array([s[0] for s in starts])
    assert np.abs(tilts).max() <= 0.01 and np.abs(tilts).max() > 0.009
    assert all(s[1:].tolist() == [0.0, 0.0, 0.0] for s in starts)
    assert not np.array_equal(Bicycle(seed=8).reset()[0], starts[0])
    assert np.array_equal(a.reset(seed=3)[0], Bicycle(seed=3).reset()[0])
    path = [a.step(0)[0] for _ in range(3)]
    b.reset(seed=3)
    assert all(np.array_equal(p, b.step(0)[0]) for p in path)  # the noise is seeded too
    d1, d2 = det(), det()
    d1.set_state([0.05, 0.1, 0.2, -0.3])
    d2.set_state([0.05, 0.1, 0.2, -0.3])
    assert np.array_equal(d1.step(3)[0], d2.step(3)[0])


def test_max_steps_truncates() -> None:
    env = make_env("bicycle", {"max_steps": "2", "deterministic": "true"}, seed=0)
    env.reset()
    assert [env.step(0)[3] for _ in range(2)] == [False, True]
    assert Bicycle(seed=0).max_steps == 0


@pytest.mark.parametrize("all_actions", [False, True])
def test_reward_model_matches_the_real_rewards(all_actions: bool) -> None:
    env = Bicycle(all_actions=all_actions, seed=2)
    rng = np.random.default_rng(1)
    n = env.spec.num_actions
    xs, acts, ys, rewards, ends = [], [], [], [], []
    while len(xs) < 3000:
        s = rng.uniform([-math.pi / 15, -2.5, -1.3963, -9], [math.pi / 15, 2.5, 1.3963, 9])
        s[0] = math.copysign(math.pi / 15, s[0]) - s[0] * 0.05  # near the edge, half fall
        env.set_state(s)
        a = int(rng.integers(n))
        s2, r, term, _, _ = env.step(a)
        for v, store in ((s, xs), (a, acts), (s2, ys), (r, rewards), (term, ends)):
            store.append(v)
    assert env.spec.reward_model is not None
    reward, terminal = env.spec.reward_model.evaluate(np.array(xs), np.array(acts),
                                                      np.array(ys))
    assert 100 < sum(ends) < 2900
    assert np.array_equal(reward, rewards) and np.array_equal(terminal, np.array(ends, float))


def test_random_play_stays_inside_the_clips() -> None:
    env = Bicycle(seed=5)
    rng = np.random.default_rng(0)
    top = np.zeros(4)
    for e in range(200):
        env.reset()
        a, done, k = 0, False, 0
        while not done:
            a = int(rng.integers(5)) if k % (1 + e % 40) == 0 else a
            s, _, done, _, _ = env.step(a)
            top, k = np.maximum(top, np.abs(s)), k + 1
    assert top[0] > math.pi / 15 and top[1] < 3.0 and top[3] < 12.0
