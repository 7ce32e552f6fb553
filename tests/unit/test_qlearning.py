"""Q-learning: hand-computed updates, convergence to Q* on a chain, tiles, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.qlearning import QLearningAgent, policy_rows
from shared.codec import decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

N = 5  # chain states 0..4; 4 is the goal
CHAIN = EnvSpec(name="chain", num_actions=2, features=(FeatureSpec(name="x", min=0, max=N - 1),),
                reward_min=-1, reward_max=10)
LINE = EnvSpec(name="line", num_actions=2,
               features=(FeatureSpec(name="x", min=0.0, max=1.0, discrete=False),),
               reward_min=-1, reward_max=0)
GAMMA = 0.9


def s(x: float) -> np.ndarray:
    return np.array([x], dtype=np.float64)


def tr(x: float, a: int, r: float, x2: float, terminal: bool = False) -> Transition:
    return Transition(s(x), a, r, s(x2), terminal)


def chain_step(x: int, a: int) -> Transition:
    """Deterministic chain: action 1 moves right, 0 left (wall at 0); -1 per step,
    +10 and terminal on reaching the goal."""
    x2 = min(x + 1, N - 1) if a == 1 else max(x - 1, 0)
    if x2 == N - 1:
        return tr(x, a, 10.0, x2, terminal=True)
    return tr(x, a, -1.0, x2)


def chain_q_star() -> np.ndarray:
    q = np.zeros((N - 1, 2))
    for _ in range(500):
        v = np.append(q.max(axis=1), 0.0)  # the goal is terminal: worth 0 after arriving
        for x in range(N - 1):
            for a in (0, 1):
                t = chain_step(x, a)
                q[x, a] = t.r + (0.0 if t.terminal else GAMMA * v[int(t.s2[0])])
    return q


def test_hand_computed_updates() -> None:
    agent = QLearningAgent(CHAIN, alpha=0.3, gamma=0.99)
    assert agent.absorb([tr(0, 1, -1.0, 1)])
    assert agent.q_row(s(0)).tolist() == pytest.approx([0.0, -0.3])
    agent.absorb([tr(1, 0, 2.0, 0)])  # max Q(0) = 0
    assert agent.q_row(s(1))[0] == pytest.approx(0.6)
    agent.absorb([tr(0, 1, -1.0, 1)])  # -0.3 + 0.3 (-1 + 0.99 * 0.6 + 0.3)
    assert agent.q_row(s(0))[1] == pytest.approx(-0.3 + 0.3 * (-1 + 0.99 * 0.6 + 0.3))
    # A terminal does not bootstrap; a truncation (terminal=False) does.
    agent.absorb([tr(2, 1, 5.0, 1, terminal=True)])
    assert agent.q_row(s(2))[1] == pytest.approx(1.5)
    agent.absorb([tr(3, 1, 0.0, 1, terminal=False)])
    assert agent.q_row(s(3))[1] == pytest.approx(0.3 * 0.99 * 0.6)
    # Unseen states read 0.
    assert agent.q_values(np.array([[4.0]])).tolist() == [[0.0, 0.0]]


def test_converges_to_q_star_on_a_chain() -> None:
    agent = QLearningAgent(CHAIN, alpha=0.5, gamma=GAMMA)
    for _ in range(300):
        agent.absorb([chain_step(x, a) for x in range(N - 1) for a in (0, 1)])
    states = np.arange(N - 1, dtype=float)[:, None]
    np.testing.assert_allclose(agent.q_values(states), chain_q_star(), atol=1e-6)


def test_learns_the_chain_from_its_own_experience() -> None:
    agent = QLearningAgent(CHAIN, alpha=0.5, gamma=GAMMA, epsilon=0.2, seed=3)
    for _ in range(300):
        x = 0
        for _ in range(50):
            t = chain_step(x, agent.act(s(x)))
            agent.absorb([t])
            if t.terminal:
                break
            x = int(t.s2[0])
    q = agent.q_values(np.arange(N - 1, dtype=float)[:, None])
    assert np.all(q.argmax(axis=1) == 1)
    np.testing.assert_allclose(q[:, 1], chain_q_star()[:, 1], atol=0.05)


def test_touched_states() -> None:
    agent = QLearningAgent(CHAIN)
    agent.absorb([tr(0, 1, -1.0, 1), tr(1, 1, -1.0, 2), tr(0, 0, -1.0, 0)])
    assert sorted(agent.touched_states()[:, 0].tolist()) == [0.0, 1.0]
    assert agent.touched_states().shape == (0, 1)


def test_tiles_step_size_and_generalisation() -> None:
    agent = QLearningAgent(LINE, alpha=0.3, gamma=0.99)  # continuous: 10 x 10 tiles default
    assert agent.tiles is not None and agent.tiles.coder.tilings == 10
    agent.absorb([Transition(s(0.5), 0, -1.0, s(0.5), True)])
    q = agent.q_values(np.array([[0.5], [0.52], [0.9]]))[:, 0]
    assert q[0] == pytest.approx(-0.3)  # one update moves Q(s,a) by alpha * error
    assert -0.3 < q[1] < 0.0  # a neighbour generalises
    assert q[2] == 0.0  # a far state does not
    assert agent.q_values(np.array([[0.5]]))[0, 1] == 0.0  # the other action neither


def test_bins() -> None:
    agent = QLearningAgent(LINE, nstates=4)
    agent.absorb([Transition(s(0.1), 1, -1.0, s(0.1), True)])
    assert agent.q_values(np.array([[0.2], [0.3]]))[:, 1].tolist() == [-0.3, 0.0]


def test_state_dict_round_trip() -> None:
    for spec, kw in ((CHAIN, {}), (LINE, {"tilings": 4}), (LINE, {"nstates": 8})):
        agent = QLearningAgent(spec, **kw)
        for x in (0, 1, 2, 3):
            agent.absorb([Transition(s(x / 4), 1, -1.0, s((x + 1) / 4), False)])
        d = decode(encode(agent.state_dict()))
        other = QLearningAgent(spec, **kw)
        other.load_state_dict(d)
        probe = np.linspace(0, 1, 9)[:, None]
        np.testing.assert_array_equal(other.q_values(probe), agent.q_values(probe))
        with pytest.raises(ValueError):
            QLearningAgent(spec, **kw).load_state_dict({**d, "agent": "rmax"})


def test_rejects_bad_transitions() -> None:
    agent = QLearningAgent(CHAIN)
    with pytest.raises(ValueError):
        agent.absorb([tr(0, 2, -1.0, 1)])
    with pytest.raises(ValueError):
        agent.absorb([tr(0, 1, float("nan"), 1)])


def test_policy_rows() -> None:
    agent = QLearningAgent(CHAIN)
    agent.absorb([tr(0, 1, -1.0, 1), tr(1, 1, -1.0, 2)])
    states, q = policy_rows(agent, s(2))
    assert states[:, 0].tolist() == [0.0, 1.0, 2.0]
    assert q.tolist() == [[0.0, -0.3], [0.0, -0.3], [0.0, 0.0]]
    states, q = policy_rows(agent, s(1))  # nothing touched since: just the current state
    assert states.tolist() == [[1.0]] and q.shape == (1, 2)
