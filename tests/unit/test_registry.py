"""Env registry: names, option parsing and the errors a person sees."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.registry import ENV_NAMES, env_options, make_env
from services.env.taxi import Taxi


def test_names() -> None:
    assert "taxi" in ENV_NAMES
    assert set(env_options("taxi")) == {"deterministic", "fickle", "hints", "bins", "bin_align"}


def test_default_taxi_is_stochastic_and_fickle() -> None:
    env = make_env("taxi", {}, seed=1)
    assert isinstance(env, Taxi)
    assert env.stochastic and env.fickle and env.spec.stochastic
    assert isinstance(make_env("Taxi", None, seed=None), Taxi)


@pytest.mark.parametrize(
    ("text", "value"),
    [("true", True), ("TRUE", True), (" yes ", True), ("1", True), ("on", True),
     ("false", False), ("False", False), ("no", False), ("0", False), ("off", False)],
)
def test_bool_parsing(text: str, value: bool) -> None:
    env = make_env("taxi", {"deterministic": text}, seed=0)
    assert isinstance(env, Taxi)
    assert env.stochastic is (not value)
    assert env.fickle is (not value)  # deterministic drops the fickle passenger


def test_fickle_option_overrides() -> None:
    env = make_env("taxi", {"deterministic": "true", "fickle": "true"}, seed=0)
    assert isinstance(env, Taxi)
    assert not env.stochastic and env.fickle
    env = make_env("taxi", {"fickle": "false"}, seed=0)
    assert isinstance(env, Taxi)
    assert env.stochastic and not env.fickle


def test_typed_values_accepted() -> None:
    env = make_env("taxi", {"deterministic": True}, seed=0)  # type: ignore[dict-item]
    assert isinstance(env, Taxi) and not env.stochastic
    with pytest.raises(ValueError, match="deterministic"):
        make_env("taxi", {"deterministic": 1.5}, seed=0)  # type: ignore[dict-item]


def test_seed_is_passed() -> None:
    a = make_env("taxi", {}, seed=42).reset()[0]
    b = make_env("taxi", {}, seed=42).reset()[0]
    assert np.array_equal(a, b)
    firsts = {tuple(make_env("taxi", {}, seed=s).reset()[0]) for s in range(20)}
    assert len(firsts) > 1


def test_unknown_env() -> None:
    with pytest.raises(ValueError, match="unknown env 'chess'.*taxi"):
        make_env("chess", {}, seed=0)


def test_unknown_option_lists_allowed() -> None:
    with pytest.raises(ValueError) as exc:
        make_env("taxi", {"noisy": "true"}, seed=0)
    msg = str(exc.value)
    assert "'noisy'" in msg and "deterministic" in msg and "fickle" in msg


@pytest.mark.parametrize("bad", ["maybe", "", "2", "tru"])
def test_unparsable_value(bad: str) -> None:
    with pytest.raises(ValueError) as exc:
        make_env("taxi", {"fickle": bad}, seed=0)
    msg = str(exc.value)
    assert "'fickle'" in msg and repr(bad) in msg and "bool" in msg


@pytest.mark.parametrize("name", ENV_NAMES)
@pytest.mark.parametrize("options", [{}, {"deterministic": "true"}])
def test_every_env_builds_and_stays_in_its_spec(name: str, options: dict[str, str]) -> None:
    env = make_env(name, options, seed=3)
    spec = env.spec
    assert "deterministic" in env_options(name)
    rng = np.random.default_rng(0)
    s, _ = env.reset()
    assert spec.state_problem(s) is None, spec.state_problem(s)
    for _ in range(50):
        s, r, terminated, truncated, _ = env.step(int(rng.integers(spec.num_actions)))
        assert spec.state_problem(s) is None, spec.state_problem(s)
        assert spec.reward_min - 1e-9 <= r <= spec.reward_max + 1e-9
        assert not truncated  # the env service applies the step cap, never the env
        assert spec.episodic or not terminated
        if terminated:
            s, _ = env.reset()
    for t in env.seed_experiences():
        assert spec.state_problem(t.s) is None and spec.state_problem(t.s2) is None


@pytest.mark.parametrize(("name", "options"), [
    ("fuelworld", {"highvar": "true"}), ("mountaincar", {"delay": "2"}),
    ("tworooms", {"delay": "2"}), ("carvel", {"lag": "true", "random_targets": "false"}),
])
def test_env_specific_options(name: str, options: dict[str, str]) -> None:
    env = make_env(name, options, seed=0)
    s, _ = env.reset()
    assert env.spec.state_problem(s) is None
    with pytest.raises(ValueError):
        make_env(name, {"delay": "-1"} if "delay" in options else {"nosuch": "1"}, seed=0)
