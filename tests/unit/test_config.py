from __future__ import annotations

from pathlib import Path

import pytest

from services.agents import make_learner
from shared.config import ConfigError, dump, load


def test_defaults_round_trip_through_toml(tmp_path: Path) -> None:
    cfg = load(None, {"actor.rate_hz": 50.0, "env.options": {"deterministic": "true"}})
    path = tmp_path / "c.toml"
    path.write_text(dump(cfg))
    again = load(path)
    assert again == cfg
    assert again.actor.rate_hz == 50.0


@pytest.mark.parametrize("text, key, words", [
    ("[actor]\nrate_hz = -1\n", "actor.rate_hz", "greater than 0"),
    ("[actor]\nratehz = 1\n", "actor.ratehz", "unknown key"),
    ("[bus]\nconnect = ['127.0.0.1:7447']\n", "bus.connect", "tcp/127.0.0.1:7447"),
    ("[run]\nname = 'a/b'\n", "run.name", "letters"),
    ("[env]\nmax_steps = 'many'\n", "env.max_steps", "integer"),
])
def test_errors_name_the_key(tmp_path: Path, text: str, key: str, words: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load(path)
    assert key in str(err.value) and words in str(err.value)


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load(tmp_path / "none.toml")
    bad = tmp_path / "x.toml"
    bad.write_text("[actor\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(bad)


def test_configuration_reference_is_current() -> None:
    from rtmba.config_doc import render

    doc = Path(__file__).resolve().parents[2] / "docs" / "configuration.md"
    assert doc.read_text() == render(), "run: python -m rtmba.config_doc > docs/configuration.md"


def test_deploy_configs_load() -> None:
    root = Path(__file__).resolve().parents[2] / "deploy"
    files = sorted(root.rglob("*.toml"))
    assert files
    for path in files:
        load(path)


def test_history_must_agree_between_model_and_planner(tmp_path: Path) -> None:
    from services.agents import resolve
    from services.env.registry import make_env

    spec = make_env("tworooms", None, 0).spec
    path = tmp_path / "h.toml"
    path.write_text("[learner]\nagent = 'texplore'\noptions = { history = 2 }\n")
    with pytest.raises(ValueError, match="planner.options.history"):
        resolve(load(path), spec)
    path.write_text("[learner]\nagent = 'texplore'\noptions = { history = 2 }\n"
                    "[planner]\nalgorithm = 'uct'\noptions = { history = 2 }\n")
    assert resolve(load(path), spec).planner_options.history == 2


def test_the_mountain_car_example_builds_its_agent() -> None:
    from services.env.registry import make_env

    cfg = load(Path(__file__).parents[2] / "examples" / "mountaincar-bins.toml")
    assert cfg.run.agent == "texplore"
    env = make_env(cfg.env.name, cfg.env.options, seed=1)
    assert [(f.min, f.max) for f in env.spec.features] == [(0, 10)] * 2  # zero-aligned
    agent = make_learner(env.spec, cfg.learner)
    assert agent.model.leaf_shrink == 2.0


def test_the_example_configs_load_and_their_agents_resolve() -> None:
    from services.agents import resolve
    from services.env.registry import make_env

    examples = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.toml"))
    assert len(examples) >= 3
    for path in examples:
        config = load(str(path))
        if config.run.agent != "texplore":
            continue
        env = make_env(config.env.name, config.env.options, 0)
        chosen = config.planner.algorithm if "algorithm" in config.planner.model_fields_set \
            else None
        resolve(config, env.spec, chosen)  # every option checked against its class
        make_learner(env.spec, config.learner)  # the learner's options suit the env
