"""SARSA(lambda): pairing of consecutive experiences, episode ends, traces, tiles."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.sarsa import SarsaLambdaAgent
from shared.codec import decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

N = 5
CHAIN = EnvSpec(name="chain", num_actions=2, features=(FeatureSpec(name="x", min=0, max=N - 1),),
                reward_min=-1, reward_max=10)
LINE = EnvSpec(name="line", num_actions=2,
               features=(FeatureSpec(name="x", min=0.0, max=1.0, discrete=False),),
               reward_min=-1, reward_max=10)


def s(x: float) -> np.ndarray:
    return np.array([x], dtype=np.float64)


def tr(x: float, a: int, r: float, x2: float, terminal: bool = False) -> Transition:
    return Transition(s(x), a, r, s(x2), terminal)


def test_update_waits_for_the_next_action() -> None:
    agent = SarsaLambdaAgent(CHAIN, alpha=0.3, gamma=0.99, lam=0.0)
    assert agent.tiles.coder.tilings == 1  # all discrete: tabular SARSA
    agent.tiles.w[1] = [0.0, 2.0]  # Q(1, left) = 0, Q(1, right) = 2 (one tile per state)
    assert agent.absorb([tr(0, 1, -1.0, 1)]) is False  # pending: no a' yet
    assert agent.q_row(s(0))[1] == 0.0
    assert agent.absorb([tr(1, 0, 0.0, 0)])  # a' = left: target -1 + 0.99 * Q(1, left)
    assert agent.q_row(s(0))[1] == pytest.approx(0.3 * -1.0)
    # A terminal closes the episode at once (and first settles its predecessor).
    agent.absorb([tr(0, 1, 5.0, 1, terminal=True)])
    assert agent.q_row(s(1))[0] == pytest.approx(0.3 * 0.99 * -0.3)  # a' = right from 0
    assert agent.q_row(s(0))[1] == pytest.approx(-0.3 + 0.3 * (5.0 + 0.3))
    assert agent._pending is None


def test_truncation_bootstraps_from_the_expected_value() -> None:
    agent = SarsaLambdaAgent(CHAIN, alpha=0.5, gamma=0.9, lam=0.0, epsilon=0.1)
    agent.tiles.w[2] = [4.0, 0.0]  # Q(2) = [4, 0]: expected 0.95 * 4 + 0.05 * 0 = 3.8
    agent.absorb([tr(1, 1, -1.0, 2)])
    assert agent.end_episode()
    assert agent.q_row(s(1))[1] == pytest.approx(0.5 * (-1.0 + 0.9 * 3.8))
    assert not agent.end_episode()  # nothing pending any more
    # Without end_episode: a next experience that starts elsewhere means a reset.
    other = SarsaLambdaAgent(CHAIN, alpha=0.5, gamma=0.9, lam=0.0, epsilon=0.1)
    other.tiles.w[2] = [4.0, 0.0]
    other.absorb([tr(1, 1, -1.0, 2), tr(0, 0, -1.0, 0)])
    assert other.q_row(s(1))[1] == pytest.approx(0.5 * (-1.0 + 0.9 * 3.8))
    assert other._pending is not None and other._pending.s[0] == 0.0


def test_traces_carry_a_terminal_reward_back_in_one_episode() -> None:
    episode = [tr(0, 1, 0.0, 1), tr(1, 1, 0.0, 2), tr(2, 1, 0.0, 3), tr(3, 1, 10.0, 4, True)]
    lam0 = SarsaLambdaAgent(CHAIN, gamma=0.9, lam=0.0)
    lam0.absorb(episode)
    assert lam0.q_row(s(0))[1] == 0.0  # one-step SARSA: only the last pair learned
    lam = SarsaLambdaAgent(CHAIN, alpha=0.3, gamma=0.9, lam=0.9)
    lam.absorb(episode)
    q = [lam.q_row(s(x))[1] for x in range(4)]
    assert q[3] == pytest.approx(3.0)
    # Replacing traces: pair k is 3 - k steps back, its trace (gamma lambda)^(3-k).
    for k in range(3):
        assert q[k] == pytest.approx(3.0 * (0.81 ** (3 - k)))
    assert sorted(lam.touched_states()[:, 0].tolist()) == [0.0, 1.0, 2.0, 3.0]
    assert lam._trace_idx.size == 0  # the terminal cleared the traces


def test_replacing_not_accumulating() -> None:
    # 0 -> 0 (bump the wall) twice, then terminal: the trace of (0, left) stays 1 at most.
    agent = SarsaLambdaAgent(CHAIN, alpha=0.5, gamma=0.9, lam=1.0)
    agent.absorb([tr(0, 0, 0.0, 0), tr(0, 0, 0.0, 0), tr(0, 0, 1.0, 1, True)])
    # Accumulating traces would be 1 + 0.9 + 0.81 at the reward: Q = 0.5 * 2.71.
    assert agent.q_row(s(0))[0] == pytest.approx(0.5)


def test_learns_a_continuous_line_with_tiles() -> None:
    # Move right 0.1 per step from 0 to 1 (+10, terminal); left is a wall-bump; -1 per step.
    agent = SarsaLambdaAgent(LINE, alpha=0.3, gamma=0.95, lam=0.9, epsilon=0.1, tilings=8,
                             tiles=8, seed=1)
    lengths = []
    for _ in range(60):
        x, steps, done = 0.0, 0, False
        while steps < 200 and not done:
            a = agent.act(s(x))
            x2 = round(min(x + 0.1, 1.0) if a == 1 else max(x - 0.1, 0.0), 6)
            done = x2 >= 1.0
            agent.absorb([Transition(s(x), a, 10.0 if done else -1.0, s(x2), done)])
            x, steps = x2, steps + 1
        if not done:
            agent.end_episode()
        lengths.append(steps)
    assert np.mean(lengths[-10:]) < 15  # 10 steps is optimal; epsilon adds a few


def test_state_dict_round_trip() -> None:
    agent = SarsaLambdaAgent(LINE, tilings=4)
    agent.absorb([Transition(s(0.1), 1, -1.0, s(0.2), False),
                  Transition(s(0.2), 1, -1.0, s(0.3), False)])
    d = decode(encode(agent.state_dict()))
    other = SarsaLambdaAgent(LINE, tilings=4)
    other.load_state_dict(d)
    nxt = Transition(s(0.3), 0, 1.0, s(0.2), True)
    agent.absorb([nxt])
    other.absorb([nxt])
    probe = np.linspace(0, 1, 11)[:, None]
    np.testing.assert_allclose(other.q_values(probe), agent.q_values(probe))
