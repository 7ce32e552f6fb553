"""The built-in envs' seed experiences (the reference's hints) and the ``hints`` option."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.registry import ENV_NAMES, make_env
from services.env.tworooms import SOUTH, WEST


def _replay(name: str, t, opts: dict[str, str] | None = None) -> tuple:
    """What a noiseless twin of the env does from the hint's state and action."""
    env = make_env(name, {"deterministic": "true", **(opts or {})}, seed=0)
    env.set_state(t.s)
    s2, r, term, _, _ = env.step(t.a)
    return s2, r, term


def test_mountaincar_hints_reach_the_goal_and_try_each_action() -> None:
    hints = make_env("mountaincar", None, seed=4).hints()
    goal = hints[0]
    assert goal.s.tolist() == [0.58, 0.03] and goal.a == 2
    assert goal.terminal and goal.r == 0.0 and goal.s2[0] >= 0.6
    assert sorted(t.a for t in hints[1:]) == [0, 1, 2]
    for t in hints:
        s2, r, term = _replay("mountaincar", t)
        assert np.allclose(s2, t.s2) and r == t.r and term == t.terminal
    again = make_env("mountaincar", None, seed=4).hints()
    assert [t.s.tolist() for t in again] == [t.s.tolist() for t in hints]
    other = make_env("mountaincar", None, seed=5).hints()
    assert other[1].s.tolist() != hints[1].s.tolist()


def test_tworooms_hints_enter_the_goal_and_the_doorway() -> None:
    goal, door = make_env("tworooms", None, seed=1).hints()
    assert (goal.s.tolist(), goal.a, goal.s2.tolist(), goal.r, goal.terminal) == (
        [2.0, 1.0], SOUTH, [1.0, 1.0], 0.0, True)
    assert (door.s.tolist(), door.a, door.s2.tolist(), door.r, door.terminal) == (
        [2.0, 6.0], WEST, [2.0, 5.0], -1.0, False)
    # With a delay the hints are still the undelayed moves.
    delayed = make_env("tworooms", {"delay": "2"}, seed=1).hints()
    assert [t.s2.tolist() for t in delayed] == [[1.0, 1.0], [2.0, 5.0]]


def test_cartpole_hints_at_the_track_ends_fail() -> None:
    hints = make_env("cartpole", None, seed=1).hints()
    assert len(hints) == 4
    assert hints[0].terminal and hints[1].terminal
    assert all(t.r == (0.0 if t.terminal else 1.0) for t in hints)


def test_carvel_hints_cycle_through_the_actions() -> None:
    env = make_env("carvel", {"lag": "true"}, seed=3)
    hints = env.hints()
    assert len(hints) == 25
    assert [t.a for t in hints] == [i % 5 for i in range(25)]
    for t in hints:
        assert env.spec.state_problem(t.s) is None and env.spec.state_problem(t.s2) is None
        assert t.r == pytest.approx(-10 * abs(t.s[1] - t.s[0]))
        s2, r, _ = _replay("carvel", t, {"lag": "true"})
        assert np.allclose(s2, t.s2) and r == pytest.approx(t.r)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_hints_can_be_turned_off(name: str) -> None:
    assert make_env(name, {"hints": "false"}, seed=1).hints() == []
    for t in make_env(name, None, seed=1).hints():
        assert make_env(name, None, seed=1).spec.state_problem(t.s) is None


def test_a_bad_hints_value_is_named() -> None:
    with pytest.raises(ValueError, match="option 'hints'"):
        make_env("taxi", {"hints": "maybe"}, seed=1)


def test_bins_turn_continuous_features_into_bin_indices() -> None:
    env = make_env("mountaincar", {"bins": "10"}, seed=2)
    assert [(f.discrete, f.min, f.max) for f in env.spec.features] == [(True, 0, 9)] * 2
    s, info = env.reset()
    true = info["true_state"]
    assert s.tolist() == [float(int((true[0] + 1.2) / 0.18)), float(int((true[1] + 0.07) / 0.014))]
    rng = np.random.default_rng(0)
    for _ in range(300):
        s2, r, term, _, info = env.step(int(rng.integers(3)))
        assert env.spec.state_problem(s2) is None and r in (-1.0, 0.0)
        if term:
            env.reset()
    env.set_state([0.58, 0.03])
    s2, r, term, _, info = env.step(2)
    assert term and r == 0.0 and s2[0] == 9 and info["true_state"][0] >= 0.6
    goal = env.hints()[0]
    assert goal.terminal and goal.s.tolist() == [9.0, 7.0]


def test_bins_keep_discrete_features_and_refuse_a_discrete_env() -> None:
    env = make_env("carvel", {"bins": "4"}, seed=1)
    assert env.spec.features[0].max == 12  # target velocity is discrete: unchanged
    assert env.spec.features[1].max == 3
    with pytest.raises(ValueError, match="no continuous feature"):
        make_env("taxi", {"bins": "4"}, seed=1)
    with pytest.raises(ValueError, match="must be >= 1"):
        make_env("mountaincar", {"bins": "0"}, seed=1)


def test_zero_aligned_bins_centre_one_bin_on_zero() -> None:
    env = make_env("mountaincar", {"bins": "10", "bin_align": "zero"}, seed=2)
    # Widths 0.18 and 0.014: position multiples -7..3, velocity -5..5, so 11 bins each.
    assert [(f.min, f.max) for f in env.spec.features] == [(0, 10)] * 2
    rest = env.bin_of([-0.5, 0.0])[1]
    # A car nearly at rest stays in the velocity bin of 0 whichever way it drifts ...
    assert env.bin_of([-0.5, 0.0069])[1] == rest == env.bin_of([-0.5, -0.0069])[1] == 5
    # ... and leaves it half a width away, either side.
    assert env.bin_of([-0.5, 0.0071])[1] == 6 and env.bin_of([-0.5, -0.0071])[1] == 4
    assert env.bin_of([-1.2, -0.07]).tolist() == [0.0, 0.0]
    assert env.bin_of([0.6, 0.07]).tolist() == [10.0, 10.0]
    # Position -0.5 rounds to multiple -3 of 0.18 (-0.54), index -3 - (-7) = 4.
    assert env.bin_of([-0.5, 0.0])[0] == 4
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(200):
        s2, _, term, _, _ = env.step(int(rng.integers(3)))
        assert env.spec.state_problem(s2) is None
        if term:
            env.reset()


def test_bin_align_is_checked() -> None:
    with pytest.raises(ValueError, match="bin_align must be one of edges, zero"):
        make_env("mountaincar", {"bins": "10", "bin_align": "middle"}, seed=1)
    with pytest.raises(ValueError, match="needs the 'bins' option"):
        make_env("mountaincar", {"bin_align": "zero"}, seed=1)
