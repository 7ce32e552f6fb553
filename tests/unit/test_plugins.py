"""Loading user envs by name, the env SDK, seed files and the env command's forms."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from services.env.base import Environment
from services.env.plugins import PluginError, as_environment, load_user_env, resolve
from services.env.registry import make_env
from services.env.sdk import (
    DescriptionError,
    check_spec,
    describe,
    observation_problem,
    read_seeds,
)
from shared.description import EnvSpec, FeatureSpec

USER_MODULE = '''
from typing import Optional

import numpy as np

from services.env.sdk import Environment, EnvSpec, describe


class Line(Environment):
    def __init__(self, n: int = 3, scale: float = 1.0, loud: bool = False,
                 label: str = "x", cap: Optional[int] = None, seed=None, untyped=7):
        self.args = dict(n=n, scale=scale, loud=loud, label=label, cap=cap, seed=seed,
                         untyped=untyped)
        self._spec = describe("line", actions=2, features={"x": (0, n)}, reward=(0, 1))

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def reset(self, seed=None):
        return np.zeros(1), {}

    def step(self, action):
        return np.zeros(1), 0.0, False, False, {}


def make(n: int = 3, scale: float = 1.0, loud: bool = False, label: str = "x",
         cap: Optional[int] = None, seed=None, untyped=7):
    return Line(n, scale, loud, label, cap, seed, untyped)


def needs_size(size: int):
    return Line(size)


def make_gym(**kwargs):
    import gymnasium
    return gymnasium.make("MountainCar-v0")


def make_list():
    return [1, 2]


def bad_bounds():
    return describe("bad", actions=2, features={"x": (3, 1)}, reward=(0, 1))


def no_actions():
    return EnvSpec(name="bad", num_actions=0,
                   features=[{"name": "x", "min": 0, "max": 1}], reward_min=0, reward_max=1)


instance = Line(4)
NUMBER = 3
'''


@pytest.fixture
def user_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    name = f"user_env_{abs(hash(tmp_path)) % 10**8}"
    (tmp_path / f"{name}.py").write_text(USER_MODULE)
    (tmp_path / "broken_env.py").write_text("import numpy\nraise RuntimeError('boom')\n")
    (tmp_path / "needs_dep.py").write_text("import not_a_real_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    for mod in (name, "broken_env", "needs_dep"):
        sys.modules.pop(mod, None)


# -- resolving names ----------------------------------------------------------------------


def test_factory_options_are_typed_and_seed_passed(user_module: str) -> None:
    env = load_user_env(f"{user_module}:make", {"n": "5", "scale": "0.5", "loud": "yes",
                                                "label": "007", "cap": "none", "untyped": "9"},
                        seed=11)
    assert env.args == dict(n=5, scale=0.5, loud=True, label="007", cap=None, seed=11,
                            untyped=9)
    env = load_user_env(f"{user_module}:make", {"cap": "4"}, seed=None)
    assert env.args["cap"] == 4 and env.spec.features[0].max == 3


def test_class_instance_and_file_targets(user_module: str, tmp_path: Path) -> None:
    assert load_user_env(f"{user_module}:Line", {"n": "2"}, 0).spec.features[0].max == 2
    assert load_user_env(f"{user_module}:instance", {}, 0).spec.features[0].max == 4
    by_file = load_user_env(f"{tmp_path / user_module}.py:make", {"n": "6"}, 0)
    assert by_file.spec.features[0].max == 6
    # make_env hands any name with a ':' to the plugin loader
    assert make_env(f"{user_module}:make", {"n": "1"}, 0).spec.features[0].max == 1


def test_factory_returning_a_gymnasium_env_takes_adapter_options(user_module: str) -> None:
    pytest.importorskip("gymnasium")
    env = load_user_env(f"{user_module}:make_gym", {"bins": "4"}, 0)
    assert env.spec.name == "gym:MountainCar-v0"
    assert [f.max for f in env.spec.features] == [3, 3]


@pytest.mark.parametrize("target, pattern", [
    ("no_colon_here", "unknown env"),
    ("pkg.mod:", "is not package.module:factory"),
    ("definitely_missing_pkg.mod:make", "no module named 'definitely_missing_pkg'"),
    ("broken_env:make", "importing module 'broken_env'.*RuntimeError: boom"),
    ("needs_dep:make", "importing module 'needs_dep'.*not_a_real_dependency_xyz"),
    ("{m}:mkae", "'{m}' has no attribute 'mkae'.*it defines: Line, bad_bounds, make"),
    ("{m}:Line.nope", "has no attribute 'nope'"),
    ("{m}:NUMBER", "is an int, not a factory"),
    ("{m}:make_list", "gave a list.*expected an rtmba Environment"),
    ("/no/such/file.py:make", "does not exist"),
])
def test_loading_errors_name_what_was_given(user_module: str, target: str,
                                            pattern: str) -> None:
    target = target.format(m=user_module)
    with pytest.raises(ValueError, match=pattern.format(m=user_module)) as info:
        make_env(target, {}, 0)
    if ":" in target and target != "pkg.mod:":
        assert repr(target) in str(info.value) or target.split(":")[0] in str(info.value)


def test_option_errors(user_module: str) -> None:
    with pytest.raises(PluginError, match="no parameter 'sise'; it takes: n, scale, loud"):
        load_user_env(f"{user_module}:make", {"sise": "3"}, 0)
    with pytest.raises(PluginError, match="option 'n': 'three' is not an int"):
        load_user_env(f"{user_module}:make", {"n": "three"}, 0)
    with pytest.raises(PluginError, match="option 'loud': 'maybe' is not a boolean"):
        load_user_env(f"{user_module}:make", {"loud": "maybe"}, 0)
    with pytest.raises(PluginError, match="needs 'size': give --env-opt size=VALUE"):
        load_user_env(f"{user_module}:needs_size", {}, 0)
    with pytest.raises(PluginError, match="apply to gymnasium envs only"):
        load_user_env(f"{user_module}:make", {"bins": "3"}, 0)


def test_bad_descriptions_name_the_field(user_module: str) -> None:
    with pytest.raises(DescriptionError, match="feature 'x'.*min 3.0 > max 1.0"):
        load_user_env(f"{user_module}:bad_bounds", {}, 0)
    with pytest.raises(DescriptionError, match="num_actions: .*greater than or equal to 1"):
        load_user_env(f"{user_module}:no_actions", {}, 0)


def test_resolve_dotted_attribute(user_module: str) -> None:
    assert resolve(f"{user_module}:Line.step").__name__ == "step"


# -- gym: names ---------------------------------------------------------------------------


def test_gym_names_and_their_options() -> None:
    pytest.importorskip("gymnasium")
    env = make_env("gym:CartPole-v1", {"range.cart_velocity": "-3,3", "range.3": "-3.5:3.5",
                                       "bins.pole_angle": "5", "max_episode_steps": "7"}, 0)
    assert env.spec.features[2].max == 4 and env.spec.features[3].min == -3.5
    assert env.env.spec.max_episode_steps == 7
    taxi = make_env("gym:Taxi-v4", {"decode": "taxi", "kw.is_rainy": "true"}, 0)
    assert taxi.spec.dim == 4 and taxi.spec.stochastic
    decoded = make_env("gym:Taxi-v4", {"decode": "services.env.gym_adapter:taxi_decode"}, 0)
    assert decoded.spec.features[3].name == "destination"
    with pytest.raises(PluginError, match="gym:Taxi-v4 has no option 'bin'; allowed: range"):
        make_env("gym:Taxi-v4", {"bin": "3"}, 0)
    with pytest.raises(PluginError, match="'rot13' is neither a built-in decoder"):
        make_env("gym:Taxi-v4", {"decode": "rot13"}, 0)
    with pytest.raises(PluginError, match="reward_range.*is not LO,HI"):
        make_env("gym:Taxi-v4", {"reward_range": "high"}, 0)
    with pytest.raises(ValueError, match="cart_velocity"):
        make_env("gym:CartPole-v1", {}, 0)


def test_as_environment_takes_gym_envs_and_refuses_other_things() -> None:
    gym = pytest.importorskip("gymnasium")
    wrapped = as_environment(gym.make("MountainCar-v0"), {"bins": 3}, origin="test")
    assert isinstance(wrapped, Environment) and wrapped.spec.features[0].max == 2
    with pytest.raises(PluginError, match="test gave a dict"):
        as_environment({"not": "an env"}, origin="test")


# -- the SDK ------------------------------------------------------------------------------


def test_describe() -> None:
    spec = describe("robot", actions=["stop", "go"], features={
        "x": (0, 9), "speed": (-1.5, 1.5), "mode": (0, 2, True)}, reward=(-1, 1),
        discrete={"x"}, stochastic=False)
    assert spec.action_names == ("stop", "go") and spec.num_actions == 2
    assert [f.discrete for f in spec.features] == [True, False, True]
    assert describe("n", actions=3, features=[FeatureSpec(name="a", min=0, max=1)],
                    reward=(0, 0)).dim == 1


@pytest.mark.parametrize("kwargs, pattern", [
    ({"actions": 0}, "actions: an env needs at least one action"),
    ({"actions": []}, "actions: an env needs at least one action"),
    ({"features": {}}, "features: an env needs at least one feature"),
    ({"features": {"x": (5, 1)}}, "feature 'x'.*min 5.0 > max 1.0"),
    ({"features": {"x": (0, float("inf"))}}, "feature 'x'.*must be finite"),
    ({"features": {"x": (0, 1.5)}}, r"features.0 \(x\): a discrete feature .* integers"),
    ({"features": {"x": 3}}, "feature 'x': expected \\(min, max\\)"),
    ({"reward": (2, 1)}, "reward_min 2.0 > reward_max 1.0"),
    ({"reward": 5}, "reward must be \\(min, max\\)"),
    ({"discrete": {"y"}}, "discrete names \\['y'\\], which are not features"),
])
def test_describe_errors_name_the_field(kwargs: dict, pattern: str) -> None:
    args = {"actions": 2, "features": {"x": (0, 3)}, "reward": (0, 1), **kwargs}
    with pytest.raises(DescriptionError, match=pattern):
        describe("t", **args)


def test_check_spec_refuses_non_specs() -> None:
    with pytest.raises(DescriptionError, match="spec must be an EnvSpec"):
        check_spec({"name": "x"})


def test_observation_problem_names_the_field() -> None:
    spec = describe("t", actions=2, features={"x": (0, 3), "v": (-1.0, 1.0)},
                    discrete={"x"}, reward=(-1, 0))
    assert observation_problem(spec, [1, 0.5], -1) is None
    assert "shape (3,)" in observation_problem(spec, [1, 2, 3])
    assert "feature 1 (v) = 2 is outside its range [-1, 1]" in observation_problem(spec, [1, 2])
    assert "feature 0 (x) = 1.5 is not an integer" in observation_problem(spec, [1.5, 0])
    assert "feature 1 (v) = nan is not finite" in observation_problem(spec, [1, np.nan])
    assert "reward = 1 is outside its range [-1, 0]" in observation_problem(spec, [1, 0], 1.0)
    assert "reward = nan is not finite" in observation_problem(spec, [1, 0], float("nan"))
    assert "not a vector of numbers" in observation_problem(spec, ["a", "b"])


def test_read_seeds(tmp_path: Path) -> None:
    spec = EnvSpec(name="t", num_actions=2, features=(FeatureSpec(name="x", min=0, max=3),),
                   reward_min=-1, reward_max=1)
    good = tmp_path / "good.jsonl"
    good.write_text(json.dumps({"s": [0], "a": 1, "r": -1, "s2": [1], "terminal": False})
                    + "\n\n" + json.dumps({"s": [2], "a": 0, "r": 1.0, "s2": [3],
                                           "terminal": True}) + "\n")
    seeds = read_seeds(good, spec)
    assert [(t.a, t.r, t.terminal) for t in seeds] == [(1, -1.0, False), (0, 1.0, True)]
    assert seeds[1].s2.tolist() == [3.0]
    line = {"s": [0], "a": 1, "r": 0, "s2": [1], "terminal": False}
    cases = [
        ("{not json", "line 1: not JSON"),
        (json.dumps([1, 2]), "line 1: expected an object"),
        (json.dumps({k: v for k, v in line.items() if k != "r"}), "line 1: missing field r"),
        (json.dumps({**line, "extra": 1}), "line 1: unknown field extra"),
        (json.dumps({**line, "a": 2}), r"line 1: a = 2 is not an action of the env \(0..1\)"),
        (json.dumps({**line, "a": True}), "line 1: a = True is not an action"),
        (json.dumps({**line, "s2": [7]}), r"line 1: s2: feature 0 \(x\) = 7 is outside"),
        (json.dumps({**line, "s": [0, 1]}), "line 1: s: state has shape"),
        (json.dumps({**line, "s": 0}), "line 1: s must be a list"),
        (json.dumps({**line, "r": 5}), "line 1: r: reward = 5 is outside"),
        (json.dumps({**line, "terminal": 1}), "line 1: terminal must be true or false"),
    ]
    for text, pattern in cases:
        bad = tmp_path / "bad.jsonl"
        bad.write_text(text + "\n")
        with pytest.raises(ValueError, match=f"seeds file {bad} {pattern}"):
            read_seeds(bad, spec)
    with pytest.raises(ValueError, match="cannot read it"):
        read_seeds(tmp_path / "missing.jsonl", spec)


def test_example_env_and_its_seed_file() -> None:
    repo = Path(__file__).resolve().parents[2]
    env = make_env("examples.my_env:make", {"length": "5"}, 0)
    seeds = read_seeds(repo / "examples" / "seeds_delivery.jsonl", env.spec)
    assert len(seeds) == 10 and seeds[-1].terminal
    # The seed file walks the optimal path, so replaying its actions delivers the parcel.
    state, _ = env.reset(seed=0)
    total = 0.0
    for t in seeds:
        assert state.tolist() == t.s.tolist()
        state, reward, terminated, truncated, _ = env.step(t.a)
        assert state.tolist() == t.s2.tolist() and reward == t.r and terminated == t.terminal
        total += reward
    assert total == 1.0 and not truncated
    assert env.seed_experiences()[0].r == 10.0


# -- the command line ---------------------------------------------------------------------


def test_env_command_forms(tmp_path: Path) -> None:
    from rtmba.cli import build_parser, service_config

    def cfg(*argv: str):
        return service_config(build_parser().parse_args(["env", *argv]))

    assert cfg("--name", "taxi").env.name == "taxi"
    assert cfg().env.name == "taxi"
    assert cfg("serve", "examples.my_env:make").env.name == "examples.my_env:make"
    gym_cfg = cfg("gym", "CartPole-v1", "--range", "cart_velocity=-3,3", "--range",
                  "3=-3,3", "--bins", "6", "--env-opt", "max_episode_steps=50")
    assert gym_cfg.env.name == "gym:CartPole-v1"
    assert gym_cfg.env.options == {"range.cart_velocity": "-3,3", "range.3": "-3,3",
                                   "bins": "6", "max_episode_steps": "50"}
    assert cfg("gym", "gym:Taxi-v4", "--decode", "taxi").env.options == {"decode": "taxi"}
    seeds = tmp_path / "s.jsonl"
    assert cfg("--seeds", str(seeds)).env.seeds_file == str(seeds.resolve())
    from shared.config import ConfigError

    with pytest.raises(ConfigError, match="rtmba env serve takes one TARGET"):
        cfg("serve")
    with pytest.raises(ConfigError, match="no --name"):
        cfg("gym", "Taxi-v4", "--name", "taxi")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["env", "taxi"])


def test_run_flags_reach_the_options() -> None:
    from rtmba.cli import build_parser
    from rtmba.env_flags import user_env_options

    args = build_parser().parse_args(["run", "--env", "gym:Taxi-v4", "--decode", "taxi",
                                      "--seeds", "x.jsonl", "--env-opt", "a=b"])
    assert user_env_options(args) == {"a": "b", "decode": "taxi"}
    assert args.seeds == "x.jsonl"


def test_user_module_in_current_directory(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "cwd_env_mod.py").write_text(textwrap.dedent('''
        from services.env.sdk import Environment, describe
        import numpy as np

        class E(Environment):
            spec = describe("cwd", actions=1, features={"x": (0, 0)}, reward=(0, 0))
            def reset(self, seed=None):
                return np.zeros(1), {}
            def step(self, action):
                return np.zeros(1), 0.0, True, False, {}
    '''))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    try:
        assert load_user_env("cwd_env_mod:E", {}, 0).spec.name == "cwd"
    finally:
        sys.modules.pop("cwd_env_mod", None)
