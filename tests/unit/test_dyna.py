"""Dyna-Q: one real update as Q-learning, k simulated updates from the learned model."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.dyna import DynaAgent
from services.learner.qlearning import QLearningAgent
from shared.codec import decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

N = 6
CHAIN = EnvSpec(name="chain", num_actions=2, features=(FeatureSpec(name="x", min=0, max=N - 1),),
                reward_min=-1, reward_max=10)
GAMMA = 0.9


def s(x: float) -> np.ndarray:
    return np.array([x], dtype=np.float64)


def chain_step(x: int, a: int) -> Transition:
    x2 = min(x + 1, N - 1) if a == 1 else max(x - 1, 0)
    done = x2 == N - 1
    return Transition(s(x), a, 10.0 if done else -1.0, s(x2), done)


def q_star() -> np.ndarray:
    q = np.zeros((N - 1, 2))
    for _ in range(300):
        v = np.append(q.max(axis=1), 0.0)
        for x in range(N - 1):
            for a in (0, 1):
                t = chain_step(x, a)
                q[x, a] = t.r + (0.0 if t.terminal else GAMMA * v[int(t.s2[0])])
    return q


def test_k0_is_q_learning() -> None:
    dyna = DynaAgent(CHAIN, alpha=0.3, gamma=GAMMA, k=0)
    ql = QLearningAgent(CHAIN, alpha=0.3, gamma=GAMMA)
    batch = [chain_step(x, a) for x in (0, 1, 2, 1, 0, 4, 3) for a in (1, 0)]
    dyna.absorb(batch)
    ql.absorb(batch)
    probe = np.arange(N, dtype=float)[:, None]
    np.testing.assert_allclose(dyna.q_values(probe), ql.q_values(probe))
    assert dyna.simulated == 0


def test_planning_propagates_values_after_one_pass() -> None:
    # Every pair once, walking away from the goal (the worst order for one-step backups):
    # plain Q-learning learns only the last step's value, Dyna with k updates reaches Q*.
    batch = [chain_step(x, a) for x in range(N - 1) for a in (0, 1)]
    dyna = DynaAgent(CHAIN, alpha=0.5, gamma=GAMMA, k=1000, seed=2)
    dyna.absorb(batch)
    probe = np.arange(N - 1, dtype=float)[:, None]
    np.testing.assert_allclose(dyna.q_values(probe), q_star(), atol=1e-3)
    ql = QLearningAgent(CHAIN, alpha=0.5, gamma=GAMMA)
    ql.absorb(batch)
    assert np.abs(ql.q_values(probe) - q_star()).max() > 1.0
    assert dyna.simulated == 1000 * len(batch)
    assert dyna.num_pairs == 2 * (N - 1)
    assert sorted(dyna.touched_states()[:, 0].tolist()) == list(range(N - 1))  # not the goal
    assert dyna.touched_states().shape == (0, 1)


def test_model_samples_the_empirical_distribution() -> None:
    # One pair, two outcomes 30 / 70: simulated targets average to the expectation.
    spec = EnvSpec(name="fork", num_actions=1,
                   features=(FeatureSpec(name="x", min=0, max=2),), reward_min=0, reward_max=1)
    dyna = DynaAgent(spec, alpha=0.002, gamma=0.5, k=0, reservoir=1000, seed=0)
    outcomes = [Transition(s(0), 0, 1.0, s(1), True)] * 30 + \
        [Transition(s(0), 0, 0.0, s(2), True)] * 70
    dyna.absorb(outcomes)
    assert dyna._pair_n[0] == 100
    dyna.k = 50000
    dyna.absorb([Transition(s(0), 0, 0.0, s(2), True)])
    assert dyna.q_row(s(0))[0] == pytest.approx(30 / 101, abs=0.04)
    # A small reservoir keeps a bounded, uniform sample of every outcome.
    small = DynaAgent(spec, k=0, reservoir=8, seed=1)
    small.absorb(outcomes)
    assert small._pair_n[0] == 100
    assert set(small._out_r[0, :8].tolist()) <= {0.0, 1.0}


def test_learns_the_chain_quickly() -> None:
    agent = DynaAgent(CHAIN, gamma=GAMMA, epsilon=0.1, k=200, seed=5)
    lengths = []
    for _ in range(15):
        x, steps = 0, 0
        while steps < 100:
            t = chain_step(x, agent.act(s(x)))
            agent.absorb([t])
            x, steps = int(t.s2[0]), steps + 1
            if t.terminal:
                break
        lengths.append(steps)
    assert np.mean(lengths[-5:]) <= 7  # 5 steps is optimal


def test_state_dict_round_trip() -> None:
    agent = DynaAgent(CHAIN, k=50, seed=0)
    agent.absorb([chain_step(x, 1) for x in range(3)])
    d = decode(encode(agent.state_dict()))
    other = DynaAgent(CHAIN, k=50, seed=0)
    other.load_state_dict(d)
    probe = np.arange(N, dtype=float)[:, None]
    np.testing.assert_array_equal(other.q_values(probe), agent.q_values(probe))
    assert other.num_pairs == agent.num_pairs == 3
    with pytest.raises(ValueError):
        DynaAgent(CHAIN, reservoir=4).load_state_dict(d)
    bad = {**d, "pair_row": np.array([0, 0, 0])}
    with pytest.raises(ValueError):
        DynaAgent(CHAIN).load_state_dict(bad)
