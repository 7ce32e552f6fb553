"""The gymnasium adapter: spaces to features, decoders, user ranges, bins, end flags."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from services.env.gym_adapter import GymAdapterError, GymEnv, parse_range, taxi_decode  # noqa: E402
from services.env.sdk import observation_problem  # noqa: E402

CARTPOLE_RANGES = {"cart_velocity": (-3.0, 3.0), "pole_angular_velocity": (-3.5, 3.5)}


class Toy(gym.Env):
    """A configurable little env for the space shapes gymnasium's own envs do not cover."""

    def __init__(self, observation_space: Any, action_space: Any, obs: Any = None) -> None:
        self.observation_space = observation_space
        self.action_space = action_space
        self._obs = obs if obs is not None else observation_space.sample()
        self.actions: list[int] = []

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        return self._obs, {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.actions.append(int(action))
        return self._obs, 0.5, False, False, {}


def rollout_problems(env: GymEnv, steps: int = 60, seed: int = 0) -> list[str]:
    rng = np.random.default_rng(seed)
    state, _ = env.reset(seed=seed)
    problems = [observation_problem(env.spec, state)]
    for _ in range(steps):
        state, reward, terminated, truncated, _ = env.step(int(rng.integers(env.spec.num_actions)))
        problems.append(observation_problem(env.spec, state, reward))
        if terminated or truncated:
            state, _ = env.reset(seed=int(rng.integers(1 << 30)))
            problems.append(observation_problem(env.spec, state))
    return [p for p in problems if p is not None]


def test_taxi_decoded_into_its_four_variables() -> None:
    env = GymEnv("Taxi-v4", decode=taxi_decode)
    spec = env.spec
    assert spec.name == "gym:Taxi-v4" and spec.num_actions == 6
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("taxi_row", 0, 4, True), ("taxi_col", 0, 4, True),
        ("passenger", 0, 4, True), ("destination", 0, 3, True)]
    assert (spec.reward_min, spec.reward_max) == (-10.0, 20.0)
    assert spec.stochastic is False
    unwrapped = env.env.unwrapped
    for s in range(500):
        assert taxi_decode(s) == tuple(unwrapped.decode(s))
    assert rollout_problems(env) == []


def test_taxi_undecoded_is_one_integer_feature() -> None:
    env = GymEnv("Taxi-v4")
    assert [(f.name, f.min, f.max) for f in env.spec.features] == [("state", 0, 499)]
    state, _ = env.reset(seed=3)
    assert state.shape == (1,) and state[0] == int(state[0])


def test_a_plain_decode_function_gets_its_ranges_by_enumeration() -> None:
    env = GymEnv("Taxi-v4", decode=lambda s: (s // 100, s % 100 / 2))
    f0, f1 = env.spec.features
    assert (f0.name, f0.min, f0.max, f0.discrete) == ("x0", 0, 4, True)
    assert (f1.min, f1.max, f1.discrete) == (0, 49.5, False)


def test_decode_errors_say_what_is_wrong() -> None:
    with pytest.raises(GymAdapterError, match="decode failed"):
        GymEnv("Taxi-v4", decode=lambda s: 1 / 0)
    with pytest.raises(GymAdapterError, match="decode applies to Discrete"):
        GymEnv("MountainCar-v0", decode=taxi_decode)


def test_cartpole_without_velocity_ranges_names_the_dimensions() -> None:
    with pytest.raises(GymAdapterError) as info:
        GymEnv("CartPole-v1")
    msg = str(info.value)
    assert "dimensions 1 (cart_velocity" in msg and "3 (pole_angular_velocity" in msg
    assert "--range cart_velocity=LO,HI" in msg
    with pytest.raises(GymAdapterError, match="pole_angular_velocity"):
        GymEnv("CartPole-v1", ranges={"cart_velocity": (-3, 3)})


def test_cartpole_with_ranges_clips_values_beyond_them() -> None:
    env = GymEnv("CartPole-v1", ranges=CARTPOLE_RANGES)
    names = [f.name for f in env.spec.features]
    assert names == ["cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"]
    assert env.spec.features[1].min == -3 and not env.spec.features[1].discrete
    assert env.spec.stochastic is False
    big = np.array([0.1, 9.0, 0.05, -9.0], dtype=np.float32)
    assert env.observation(big).tolist() == pytest.approx([0.1, 3.0, 0.05, -3.5])
    assert env.clipped == 2
    unclipped = GymEnv("CartPole-v1", ranges=CARTPOLE_RANGES, clip=False)
    problem = observation_problem(unclipped.spec, unclipped.observation(big))
    assert problem is not None and "cart_velocity" in problem
    assert rollout_problems(env) == []


def test_ranges_by_index_and_bad_ranges() -> None:
    env = GymEnv("CartPole-v1", ranges={1: (-2, 2), "3": (-4, 4)})
    assert env.spec.features[3].max == 4
    with pytest.raises(GymAdapterError, match="dimension 7"):
        GymEnv("CartPole-v1", ranges={**CARTPOLE_RANGES, 7: (0, 1)})
    with pytest.raises(GymAdapterError, match="'speed', which is not a feature"):
        GymEnv("CartPole-v1", ranges={**CARTPOLE_RANGES, "speed": (0, 1)})
    with pytest.raises(GymAdapterError, match="lo < hi"):
        GymEnv("CartPole-v1", ranges={"cart_velocity": (3, -3), 3: (-1, 1)})


def test_bins_make_integer_features() -> None:
    env = GymEnv("MountainCar-v0", bins=10)
    assert [(f.name, f.min, f.max, f.discrete) for f in env.spec.features] == [
        ("position", 0, 9, True), ("velocity", 0, 9, True)]
    assert env.spec.stochastic  # bins merge states
    assert env.observation(np.array([-1.2, 0.07], dtype=np.float32)).tolist() == [0, 9]
    assert env.observation(np.array([0.6, -0.07], dtype=np.float32)).tolist() == [9, 0]
    assert rollout_problems(env) == []
    mixed = GymEnv("CartPole-v1", ranges=CARTPOLE_RANGES, bins={"pole_angle": 6})
    kinds = [f.discrete for f in mixed.spec.features]
    assert kinds == [False, False, True, False]
    assert rollout_problems(mixed) == []
    with pytest.raises(GymAdapterError, match="bins for position"):
        GymEnv("MountainCar-v0", bins={"position": 0})


def test_terminated_and_truncated_stay_apart() -> None:
    env = GymEnv("MountainCar-v0", make_kwargs={"max_episode_steps": 5})
    env.reset(seed=0)
    flags = [env.step(1)[2:4] for _ in range(5)]
    assert flags[:4] == [(False, False)] * 4 and flags[4] == (False, True)
    pole = GymEnv("CartPole-v1", ranges=CARTPOLE_RANGES)
    pole.reset(seed=0)
    for _ in range(100):
        _, reward, terminated, truncated, _ = pole.step(0)  # push left until it falls
        if terminated:
            break
    assert terminated and not truncated and reward == 1.0


def test_multidiscrete_and_shifted_actions() -> None:
    space = gym.spaces.MultiDiscrete([3, 4], start=[1, -2])
    toy = Toy(space, gym.spaces.Discrete(3, start=5), obs=np.array([2, 0]))
    env = GymEnv(toy, reward_range=(0, 1))
    assert [(f.min, f.max, f.discrete) for f in env.spec.features] == [
        (1, 3, True), (-2, 1, True)]
    assert env.spec.num_actions == 3 and env.spec.stochastic  # unknown env: assume so
    state, _ = env.reset(seed=1)
    assert state.tolist() == [2.0, 0.0]
    env.step(0)
    env.step(2)
    assert toy.actions == [5, 7]
    with pytest.raises(ValueError, match="action 3"):
        env.step(3)


def test_integer_box_gives_integer_features() -> None:
    space = gym.spaces.Box(low=0, high=7, shape=(2, 2), dtype=np.int64)
    env = GymEnv(Toy(space, gym.spaces.Discrete(2)), reward_range=(0, 1))
    assert env.spec.dim == 4 and all(f.discrete for f in env.spec.features)
    assert env.reset()[0].shape == (4,)


def test_unsupported_spaces_and_unknown_reward_range() -> None:
    box = gym.spaces.Box(-1, 1, shape=(2,))
    with pytest.raises(GymAdapterError, match="Discrete actions"):
        GymEnv(Toy(box, gym.spaces.Box(-1, 1, shape=(1,))), reward_range=(0, 1))
    with pytest.raises(GymAdapterError, match="observation_space is Dict"):
        GymEnv(Toy(gym.spaces.Dict({"a": box}), gym.spaces.Discrete(2)), reward_range=(0, 1))
    with pytest.raises(GymAdapterError, match="reward_range=LO,HI"):
        GymEnv(Toy(box, gym.spaces.Discrete(2)))
    with pytest.raises(GymAdapterError, match="reward_min"):
        GymEnv(Toy(box, gym.spaces.Discrete(2)), reward_range=(1, 0))
    with pytest.raises(GymAdapterError, match="cannot make 'NoSuchEnv-v0'"):
        GymEnv("NoSuchEnv-v0")


def test_parse_range() -> None:
    assert parse_range("-3,3") == (-3.0, 3.0)
    assert parse_range("-0.5:2") == (-0.5, 2.0)
    with pytest.raises(ValueError, match="LO,HI"):
        parse_range("3")
