"""A sharded TEXPLORE learner: S learners each training some outputs' forests on the same
experiences give, combined, exactly the model one learner gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deploy.config_check import checked
from deploy.supervisor import Supervisor
from services.agents import make_learner
from services.env.random_play import random_transitions
from services.learner.shards import shard_outputs
from shared.config import Config, ConfigError, LearnerConfig, build
from shared.description import EnvSpec
from shared.forest import inference
from shared.forest.combine import combine_parts
from shared.forest.format import ForestSnapshot
from shared.transition import Transition


def learner(spec: EnvSpec, shard: int = 0, shards: int = 1, **options: object) -> object:
    cfg = LearnerConfig(agent="texplore", seed=7, shard=shard, shards=shards,
                        options=dict(options))
    return make_learner(spec, cfg)


def trained(spec: EnvSpec, data: list[Transition], shards: int, batch: int = 25,
            **options: object) -> tuple[dict, list[tuple[dict, list[int]]]]:
    """One learner's snapshot and ``shards`` shards' (snapshot, outputs), each fed the
    experiences in batches of ``batch`` (the shards in other batches than the whole)."""
    whole = learner(spec, **options)
    for k in range(0, len(data), 50):
        whole.absorb(data[k:k + 50])
    return whole.snapshot(), parts_of(spec, data, shards, batch, **options)


def parts_of(spec: EnvSpec, data: list[Transition], shards: int, batch: int = 25,
             **options: object) -> list[tuple[dict, list[int]]]:
    """``shards`` shards' (snapshot, outputs), each fed ``data`` in batches of ``batch``."""
    parts = []
    for i in range(shards):
        part = learner(spec, i, shards, **options)
        for k in range(0, len(data), batch):
            part.absorb(data[k:k + batch])
        parts.append((part.snapshot(), sorted(part.model.owned)))
    return parts


def assert_same_snapshot(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


@pytest.fixture(scope="module")
def lightworld() -> tuple[EnvSpec, list[Transition]]:
    return random_transitions("lightworld", 500)


@pytest.fixture(scope="module")
def lightworld_whole(lightworld) -> dict:
    """One learner's snapshot of the Light World experiences."""
    spec, data = lightworld
    whole = learner(spec)
    for k in range(0, len(data), 50):
        whole.absorb(data[k:k + 50])
    return whole.snapshot()


@pytest.mark.parametrize("shards", [2, 3])
def test_light_world_shards_give_the_one_learners_model(lightworld, lightworld_whole,
                                                         shards: int) -> None:
    spec, data = lightworld
    assert spec.dim == 17
    whole, parts = lightworld_whole, parts_of(spec, data, shards)
    # Every output trained by exactly one shard; each shard only its own.
    owned = [o for _, outputs in parts for o in outputs]
    assert sorted(owned) == list(range(18))
    for body, outputs in parts:
        others = [o for o in range(18) if o not in outputs]
        assert np.all(body["tree_root"][others] == -1)
        assert np.all(body["tree_root"][outputs] >= 0)
    combined = combine_parts(parts)
    assert_same_snapshot(combined, whole)
    # The predictions a planner reads, at states seen and unseen.
    one, many = ForestSnapshot.from_dict(whole), ForestSnapshot.from_dict(combined)
    rng = np.random.default_rng(1)
    states = [t.s for t in data[::60]] + [rng.integers(0, 2, 17).astype(float) for _ in range(5)]
    for s in states:
        for a in range(spec.num_actions):
            p, q = inference.predict(one, s, a), inference.predict(many, s, a)
            for x, y in zip(p.values + p.probs, q.values + q.probs, strict=True):
                np.testing.assert_array_equal(x, y)
            assert (p.reward, p.term_prob, p.disagreement) == (q.reward, q.term_prob,
                                                              q.disagreement)


def test_light_world_joint_effects_shard_the_trained_outputs(lightworld) -> None:
    spec, data = lightworld
    whole, parts = trained(spec, data[:300], 2, joint=True)
    # Joint effects train the reward's and the joint outcome's forests only: one each.
    assert [outputs for _, outputs in parts] == [[17], [18]]
    assert_same_snapshot(combine_parts(parts), whole)


def test_m5_and_relations_outputs_combine() -> None:
    spec, data = random_transitions("mountaincar", 200)  # continuous: M5 forests
    whole, parts = trained(spec, data, 2)
    assert ForestSnapshot.from_dict(whole).output_kind[0] == 1
    assert_same_snapshot(combine_parts(parts), whole)
    spec, data = random_transitions("taxi", 200)  # relations as inputs
    whole, parts = trained(spec, data, 3)
    assert whole["relations"] > 0
    assert_same_snapshot(combine_parts(parts), whole)


def test_parts_of_different_data_or_overlapping_outputs_are_refused(lightworld) -> None:
    spec, data = lightworld
    early, late = parts_of(spec, data[:150], 2), parts_of(spec, data[:200], 2)
    with pytest.raises(ValueError, match="num_experiences"):
        combine_parts([early[0], late[1]])
    with pytest.raises(ValueError, match="both claim output 0"):
        combine_parts([early[0], (early[1][0], [0, *early[1][1]])])
    with pytest.raises(ValueError, match="does not claim"):
        combine_parts([(early[0][0], early[0][1][1:]), early[1]])
    with pytest.raises(ValueError, match="model part 1"):
        combine_parts([early[0], ({"dim": 1}, early[1][1])])


def test_shard_counts_are_checked(lightworld) -> None:
    spec, _ = lightworld
    assert shard_outputs(list(range(5)), 1, 2) == [1, 3]
    with pytest.raises(ValueError, match="19 learner shards for a model of 18 trained outputs"):
        learner(spec, 0, 19)
    with pytest.raises(ValueError, match="numbered 0 to 1"):
        LearnerConfig(agent="texplore", shard=2, shards=2)
    with pytest.raises(ValueError, match="rmax's learner cannot be sharded"):
        make_learner(spec, LearnerConfig(agent="rmax", shard=0, shards=2))


def run_config(agent: str, env: str, shards: int, **options: object) -> Config:
    return build({"run": {"agent": agent, "learner_shards": shards},
                  "env": {"name": env}, "learner": {"agent": agent, "options": options}})


def test_rtmba_run_refuses_shards_it_cannot_run_before_any_process() -> None:
    with pytest.raises(ConfigError, match="rmax's learner cannot be sharded"):
        checked(run_config("rmax", "taxi", 2), None)
    with pytest.raises(ConfigError, match=r"--learner-shards \(run.learner_shards\) 19: 19 "
                                          "learner shards for a model of 18 trained outputs"):
        checked(run_config("texplore", "lightworld", 19, joint=False), None)
    factored = checked(run_config("texplore", "lightworld", 18, joint=False), None)[0]
    assert factored.run.learner_shards == 18
    # Light World's default model learns the state's change jointly: 2 forests to split.
    with pytest.raises(ConfigError, match="model of 2 trained outputs"):
        checked(run_config("texplore", "lightworld", 3), None)


def test_the_supervisor_starts_one_learner_per_shard(tmp_path: Path) -> None:
    children = Supervisor._children(run_config("texplore", "lightworld", 3), tmp_path)
    learners = [c for c in children if c.service == "learner"]
    assert [c.name for c in learners] == ["learner0", "learner1", "learner2"]
    for k, c in enumerate(learners):
        flags = c.command[c.command.index("--id"):]
        assert flags[:4] == ["--id", f"learner{k}", "--shard", f"{k}/3"]
    alone = Supervisor._children(run_config("texplore", "lightworld", 1), tmp_path)
    (learner,) = [c for c in alone if c.service == "learner"]
    assert learner.name == "learner" and "--shard" not in learner.command
