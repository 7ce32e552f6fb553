"""The planner rebuilds the root's action history from observations, as the model does."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.registry import make_env
from services.planner.action_history import ActionHistory
from shared.messages import Observation


def _obs(episode: int, step: int, last_action: int | None, seq: int = 0) -> Observation:
    return Observation(run="r", env_id="env0", seq=seq, episode=episode, step=step,
                       state=[0.0, 0.0],
                       last_action=last_action)


def test_the_last_k_actions_most_recent_first_reset_each_episode() -> None:
    h = ActionHistory(2)
    assert h.observe(_obs(0, 0, None)) == ()
    assert h.observe(_obs(0, 1, 3)) == (3,)
    assert h.observe(_obs(0, 2, 1)) == (1, 3)
    assert h.observe(_obs(0, 3, 0)) == (0, 1)
    assert h.observe(_obs(0, 3, 0)) == (0, 1)  # the same observation again: unchanged
    assert h.observe(_obs(1, 0, None)) == ()
    assert h.observe(_obs(1, 1, 2)) == (2,)
    # Missed observations: only the action that led here is known.
    assert h.observe(_obs(1, 5, 1)) == (1,)
    # Joined mid-episode (a restarted planner): the same.
    assert ActionHistory(2).observe(_obs(4, 7, 2)) == (2,)
    assert ActionHistory(0).observe(_obs(0, 1, 3)) == ()
    with pytest.raises(ValueError, match="history"):
        ActionHistory(-1)


def test_the_uct_core_plans_and_answers_for_the_root_with_its_history() -> None:
    from services.agents import make_learner, make_planner
    from shared.config import LearnerConfig, PlannerConfig
    from shared.transition import Transition

    env = make_env("tworooms", {"delay": "2"}, 0)
    agent = make_learner(env.spec, LearnerConfig(agent="texplore", options={"history": 2}))
    s, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    batch = []
    for _ in range(300):
        a = int(rng.integers(env.spec.num_actions))
        s2, r, term, trunc, _ = env.step(a)
        batch.append(Transition(s, a, float(r), s2, bool(term)))
        s = env.reset()[0] if term or trunc else s2
    agent.model.add_batch(batch)
    core = make_planner(env.spec, PlannerConfig(algorithm="uct", options={"history": 2}), 200)
    core.load_model(agent.snapshot())
    root = np.asarray(s, dtype=np.float64)
    rows = core.step(root, True, True, 0.01, history=(1, 2))
    assert rows is not None
    assert core.planner.rollouts_from(root, (1, 2)) == 200
    assert core.planner.rollouts_from(root, ()) == 0
    assert rows.q[0] == pytest.approx(core.planner.q_values(root, (1, 2)))
