"""Car velocity control: pedal targets, the velocity update, reward, brake lag, starts."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.carvel import (
    BRAKE_DOWN,
    BRAKE_UP,
    NOTHING,
    THROTTLE_DOWN,
    THROTTLE_UP,
    CarVelocity,
)


def car(lag: bool = False, random_targets: bool = True, seed: int = 0) -> CarVelocity:
    return CarVelocity(random_targets=random_targets, lag=lag, seed=seed)


def accel(v: float, throttle: float, brake: float) -> float:
    """The reference's forces: 9.81 x each pedal, rolling resistance, -0.01 v^2, with the
    engine's idle push balancing rolling resistance plus drag at 3.1 m/s."""
    rolling = 0.01 * 9.81
    idle = rolling + 0.01 * 3.1**2
    return idle + 9.81 * throttle - 9.81 * brake - rolling - 0.01 * v * v


def test_spec() -> None:
    spec = car().spec
    assert spec.num_actions == 5
    assert [(f.name, f.min, f.max, f.discrete) for f in spec.features] == [
        ("target_vel", 0, 12, True), ("vel", 0, 12, False),
        ("throttle_target", 0, 0.4, False), ("brake_target", 0, 1.0, False)]
    assert (spec.reward_min, spec.reward_max) == (-120, 0)
    assert spec.episodic
    assert not spec.stochastic and car(lag=True).spec.stochastic


def test_throttle_and_brake_targets_step_by_tenths() -> None:
    env = car()
    env.set_state([5, 5.0, 0.0, 0.0])
    seen = [env.step(THROTTLE_UP)[0][2] for _ in range(6)]
    assert seen == [0.1, 0.2, 0.3, 0.4, 0.4, 0.4]  # exact tenths, capped at 0.4
    s, *_ = env.step(BRAKE_UP)
    assert s[2] == 0.0 and s[3] == 0.1  # braking releases the throttle target
    for _ in range(12):
        s, *_ = env.step(BRAKE_UP)
    assert s[3] == 1.0
    s, *_ = env.step(BRAKE_DOWN)
    assert s[3] == 0.9
    s, *_ = env.step(THROTTLE_UP)
    assert s[2] == 0.1 and s[3] == 0.0
    for _ in range(3):
        s, *_ = env.step(THROTTLE_DOWN)
    assert s[2] == 0.0 and s[3] == 0.0
    s, *_ = env.step(BRAKE_DOWN)
    assert s[3] == 0.0 and env.spec.state_problem(s) is None


@pytest.mark.parametrize(("v", "throttle", "brake"), [(5.0, 0.2, 0.0), (8.0, 0.0, 0.3),
                                                      (11.0, 0.4, 0.0), (3.1, 0.0, 0.0)])
def test_velocity_update_by_hand(v: float, throttle: float, brake: float) -> None:
    env = car()
    env.set_state([7, v, throttle, brake])
    s2, *_ = env.step(NOTHING)
    assert s2[1] == pytest.approx(v + accel(v, throttle, brake) / 10, abs=1e-12)
    assert s2[1] == pytest.approx(
        {5.0: 5.18081, 8.0: 7.65131, 11.0: 11.28101, 3.1: 3.1}[v], abs=1e-5)


def test_velocity_clipped_to_0_12() -> None:
    env = car()
    env.set_state([0, 0.5, 0.0, 1.0])
    assert env.step(NOTHING)[0][1] == 0.0
    env.set_state([11, 11.9, 0.4, 0.0])
    assert env.step(NOTHING)[0][1] == 12.0


def test_reward_from_the_velocity_acted_in() -> None:
    env = car()
    env.set_state([7, 2.0, 0.4, 0.0])
    s2, r, term, trunc, _ = env.step(NOTHING)
    assert r == pytest.approx(-50.0) and not term and not trunc
    _, r2, *_ = env.step(NOTHING)
    assert r2 == pytest.approx(-10 * abs(s2[1] - 7))
    env.set_state([4, 4.0, 0.0, 0.0])
    assert env.step(THROTTLE_UP)[1] == 0.0


def test_action_acts_on_the_next_step() -> None:
    # The pedal reaches a new target during the step after the action that set it.
    env = car()
    env.set_state([7, 5.0, 0.0, 0.0])
    s1, *_ = env.step(THROTTLE_UP)
    assert s1[1] == pytest.approx(5.0 + accel(5.0, 0.0, 0.0) / 10)
    s2, *_ = env.step(NOTHING)
    assert s2[1] == pytest.approx(s1[1] + accel(s1[1], 0.1, 0.0) / 10)


def test_brake_lag_trails_its_target() -> None:
    quick, slow = car(), car(lag=True)
    for env in (quick, slow):
        env.set_state([0, 10.0, 0.0, 0.0])
        for _ in range(5):
            env.step(BRAKE_UP)
    assert quick.hidden_state()["brake"] == pytest.approx(0.4)  # one step behind: 0.4
    lagged = slow.hidden_state()["brake"]
    assert 0.0 < lagged < 0.2
    assert slow.step(NOTHING)[0][1] > quick.step(NOTHING)[0][1]  # less braking so far
    for _ in range(60):
        s, *_ = slow.step(NOTHING)
        assert slow.spec.state_problem(s) is None
    assert slow.hidden_state()["brake"] == pytest.approx(0.5, abs=0.02)
    # The observation is the same either way: the pedal position is hidden.
    assert len(s) == 4


def test_random_targets_start() -> None:
    env = car(seed=2)
    starts = np.array([env.reset()[0] for _ in range(2000)])
    for i in (0, 1):
        assert set(starts[:, i].tolist()) == set(map(float, range(12)))
    assert set(np.round(starts[:, 2] * 10).tolist()) == {0, 1, 2, 3, 4}
    assert np.all(starts[:, 3] == 0)
    fixed = car(random_targets=False, seed=2)
    for _ in range(20):
        s, _ = fixed.reset()
        assert (s[0], s[1]) == (7, 2)


def test_never_terminates_and_stays_in_spec() -> None:
    for lag in (False, True):
        env = car(lag=lag, seed=4)
        rng = np.random.default_rng(lag)
        env.reset()
        for t in range(2000):
            s, r, term, trunc, _ = env.step(int(rng.integers(5)))
            assert not term and not trunc
            assert env.spec.state_problem(s) is None
            assert env.spec.reward_min <= r <= env.spec.reward_max
            if t % 100 == 99:
                env.reset()


def test_step_errors() -> None:
    env = car()
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset()
    for bad in (-1, 5, 2.5):
        with pytest.raises(ValueError):
            env.step(bad)  # type: ignore[arg-type]
    for state in ([5, 5, 0.25, 0], [5.5, 5, 0, 0], [5, 13, 0, 0]):
        with pytest.raises(ValueError):
            env.set_state(state)
