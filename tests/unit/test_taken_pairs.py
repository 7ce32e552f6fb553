"""Pairs taken for real, seen in the observations, end explicit exploration's optimism at
once, before the model that holds them arrives."""

from __future__ import annotations

import numpy as np

from services.agents import make_planner
from services.planner.taken_pairs import TakenPairs
from shared.config import PlannerConfig
from shared.messages import Observation
from tests.unit.test_forest_table import _random_taxi_model


def obs(seq: int, episode: int, step: int, state: list[float], last_action: int | None,
        terminated: bool = False) -> Observation:
    return Observation(run="r", env_id="env0", seq=seq, episode=episode, step=step,
                       state=state, last_action=last_action, terminated=terminated)


def test_consecutive_observations_give_the_pair_between_them() -> None:
    pairs = TakenPairs()
    assert pairs.observe(obs(0, 0, 0, [1.0, 2.0], None)) is None  # an episode's start
    state, action = pairs.observe(obs(1, 0, 1, [1.0, 3.0], 4))
    assert state.tolist() == [1.0, 2.0] and action == 4
    assert pairs.observe(obs(3, 0, 3, [1.0, 4.0], 1)) is None  # step 2 was missed
    assert pairs.observe(obs(4, 0, 4, [2.0, 4.0], 2, terminated=True)) is not None
    assert pairs.observe(obs(5, 1, 1, [0.0, 0.0], 0)) is None  # another episode


def test_a_pair_just_taken_stops_being_optimistic_without_a_new_model() -> None:
    env, snap = _random_taxi_model(400, seed=2)
    cfg = PlannerConfig(algorithm="value_iteration",
                        options={"exploration": "ee", "ee_reward": -0.5})
    core = make_planner(env.spec, cfg)
    core.load_model(snap.to_dict())
    root = snap.visit_states[0]
    assert core.step(root, True, True, 0.1) is not None
    raw = core._raw_table
    raised = np.argwhere(core.model.reward > raw.reward + 1e-9)
    row, action = (int(v) for v in raised[0])
    state = core.model.states[row].copy()
    before = core.q_values(state)[action]
    core.observe_pair(state, action)
    rows = core.step(state, True, False, 0.1)
    assert rows is not None and rows.full  # solved again and published whole
    assert core._raw_table is raw  # from the same table: no tabulation
    assert core.model.reward[row, action] == raw.reward[row, action]
    assert core.q_values(state)[action] < before
    assert core.table_stats()["reexplored"] == 1
    # A pair the table already counts as tried changes nothing.
    core.observe_pair(state, action)
    assert core.step(state, False, False, 0.1) is None
