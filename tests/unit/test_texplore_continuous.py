"""TEXPLORE with M5 outputs for continuous features, nstates planning, and history k."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.mountaincar import MountainCar, car_step
from services.env.registry import make_env
from services.learner.texplore import TexploreModel
from services.planner.uct import UCTPlanner
from shared.forest import inference
from shared.forest.format import KIND_C45, KIND_M5, ForestSnapshot
from shared.transition import Transition


def _random_car(n: int, seed: int = 0) -> tuple[MountainCar, list[Transition]]:
    env = MountainCar(stochastic=False, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    lo, hi = env.spec.lows, env.spec.highs
    for _ in range(n):
        s = rng.uniform(lo, hi)
        a = int(rng.integers(3))
        p, v = car_step(float(s[0]), float(s[1]), float(a - 1))
        s2 = np.array([p, v])
        done = p >= hi[0]
        out.append(Transition(s=s, a=a, r=0.0 if done else -1.0, s2=s2, terminal=bool(done)))
    return env, out


@pytest.fixture(scope="module")
def car_model() -> tuple[MountainCar, TexploreModel, list[Transition]]:
    env, data = _random_car(1200)
    model = TexploreModel(env.spec, seed=3)
    model.add_batch(data[:1000])
    return env, model, data[1000:]


def test_continuous_features_get_m5(car_model) -> None:
    env, model, _ = car_model
    snap = model.snapshot()
    assert snap.output_kind.tolist() == [KIND_M5, KIND_M5, KIND_C45, KIND_C45]
    assert np.all(snap.tree_root[:2] == -1) and np.all(snap.m5_root[:2] >= 0)
    assert TexploreModel(env.spec, m5="none").kinds.tolist() == [0, 0, 0, 0]
    assert TexploreModel(env.spec, continuous_reward=True).kinds.tolist() == [1, 1, 1, 0]


def test_velocity_change_through_snapshot(car_model) -> None:
    _, model, test = car_model
    snap = ForestSnapshot.from_dict(model.snapshot().to_dict())
    err, base = [], []
    for t in test:
        p = inference.predict(snap, t.s, t.a)
        mem = model.predict(t.s, t.a)
        np.testing.assert_allclose(p.values[1], mem.values[1], rtol=0, atol=1e-12)
        mean_v = float(p.values[1] @ p.probs[1])
        err.append(abs(mean_v - t.s2[1]))
        base.append(abs(t.s[1] - t.s2[1]))  # "no change"
    assert np.mean(err) < 1.5e-3  # velocity range 0.14: ~1%
    assert np.mean(err) < 0.5 * np.mean(base)
    # sampling picks one tree's value
    s2, r, _ = inference.sample(snap, test[0].s, test[0].a)
    assert s2.shape == (2,) and np.isfinite(s2).all() and r < 0


def test_snapshot_round_trip_with_m5(car_model) -> None:
    _, model, _ = car_model
    d = model.snapshot().to_dict()
    snap = ForestSnapshot.from_dict(d)
    for k in ("output_kind", "m5_root", "m5_feature", "m5_coef", "m5_count", "m5_range"):
        np.testing.assert_array_equal(getattr(snap, k), d[k])
    old = {k: v for k, v in d.items() if not k.startswith("m5_") and k != "output_kind"}
    old_snap = ForestSnapshot.from_dict(old)  # old snapshots still load: all C4.5
    assert old_snap.output_kind.tolist() == [0, 0, 0, 0]
    bad = dict(d, m5_left=np.full_like(d["m5_left"], -5))
    with pytest.raises(ValueError):
        ForestSnapshot.from_dict(bad)
    bad = dict(d, output_kind=np.zeros(4, np.int8))  # C4.5 output with M5 trees
    with pytest.raises(ValueError, match="C4.5 output"):
        ForestSnapshot.from_dict(bad)
    bad = dict(d, m5_coef=d["m5_coef"][:, :-1])
    with pytest.raises(ValueError, match="m5_coef"):
        ForestSnapshot.from_dict(bad)


def test_checkpoint_with_m5(car_model) -> None:
    env, model, test = car_model
    copy = TexploreModel(env.spec, seed=3)
    copy.load_state_dict(model.state_dict())
    p, q = model.predict(test[0].s, test[0].a), copy.predict(test[0].s, test[0].a)
    assert abs(float(p.values[1] @ p.probs[1]) - float(q.values[1] @ q.probs[1])) < 2e-3
    with pytest.raises(ValueError, match="output kinds"):
        TexploreModel(env.spec, m5="none").load_state_dict(model.state_dict())


def test_uct_on_mountain_car_with_nstates(car_model) -> None:
    env, model, _ = car_model
    planner = UCTPlanner(env.spec, seed=1, nstates=[12, 12])
    planner.set_model(model.snapshot(), 1)
    s = np.array([-0.5, 0.0])
    planner.plan(s, max_rollouts=300)
    q = planner.q_values(s)
    assert np.ptp(q) > 1e-3  # values differ by action
    assert planner.num_states <= 12 * 12
    with pytest.raises(ValueError, match="nstates"):
        UCTPlanner(env.spec, nstates=[10])


def _two_rooms_delay2_model(history: int) -> tuple:
    env = make_env("tworooms", {"delay": "2"}, 0)
    model = TexploreModel(env.spec, history=history, seed=0)
    rng = np.random.default_rng(0)
    s, _ = env.reset(seed=0)
    recent: list[int] = []
    for _ in range(1500):
        a = int(rng.integers(env.spec.num_actions))
        s2, r, term, trunc, _ = env.step(a)
        model.add(Transition(s=s, a=a, r=r, s2=s2, terminal=term, truncated=trunc))
        ended = term or trunc
        assert model._recent == ([] if ended else [a, *recent][:history])  # noqa: SLF001
        recent = [] if ended else [a, *recent][:history]
        s = s2
        if term or trunc:
            s, _ = env.reset()
    return env, model


def test_an_episode_cut_by_the_step_cap_leaves_the_next_one_no_history() -> None:
    """As the env and the planner do: the first experience of every episode, after a
    terminal step or a step-cap cut alike, has no earlier actions."""
    env = make_env("tworooms", {"delay": "2"}, 0)
    model = TexploreModel(env.spec, history=2, seed=0)
    s = np.array(env.reset(seed=0)[0])
    model.add(Transition(s, 1, -1.0, s, False))
    model.add(Transition(s, 2, -1.0, s, False, truncated=True))  # the cap cut the episode
    model.add(Transition(s, 3, -1.0, s, False))  # the next episode's first step
    assert [list(h) for h in model._raw["h"]] == [[-1, -1], [1, -1], [-1, -1]]  # noqa: SLF001


def test_seed_experiences_stand_alone_in_a_model_with_history() -> None:
    """Seeds are unrelated one-step episodes: none lends its action to the next one's
    history, whether learned live or replayed from the learner's checkpoint."""
    from shared.validation import experience_to_transition, transitions_to_experiences

    env = make_env("tworooms", {"delay": "2"}, 0)
    s = np.array(env.reset(seed=0)[0])
    seeds = transitions_to_experiences([Transition(s, a, -1.0, s, False) for a in (1, 2, 3)],
                                       "r", "seeds")
    live = [experience_to_transition(e) for e in seeds]
    replayed = [experience_to_transition({**e.model_dump(), "actor_id": "seeds"})
                for e in seeds]
    for transitions in (live, replayed):
        model = TexploreModel(env.spec, history=2, seed=0)
        model.add_batch(transitions)
        assert [list(h) for h in model._raw["h"]] == [[-1, -1]] * 3  # noqa: SLF001


@pytest.mark.slow
def test_history_two_rooms_delay2() -> None:
    env, model = _two_rooms_delay2_model(2)
    na = env.spec.num_actions
    assert model.n_inputs == env.spec.dim + na * 3
    snap = model.snapshot()
    assert snap.history == 2 and snap.n_inputs == env.spec.dim + 3 * na
    # With delay 2 the move seen now is the action taken two steps ago: the model predicts
    # the change from the history input, whatever the current action.
    s = np.array([2.0, 8.0])
    # expected change of each feature, by current action a and the action h taken 2 ago
    m = np.array([[[float(p.values[f] @ p.probs[f]) - s[f] for f in range(2)]
                   for p in (inference.predict(snap, s, a, [1, h]) for h in range(na))]
                  for a in range(na)])
    by_history = np.ptp(m, axis=1).sum(axis=1).mean()  # range over h, fixed a
    by_action = np.ptp(m, axis=0).sum(axis=1).mean()  # range over a, fixed h
    assert by_history > 0.5
    assert by_history > 3 * by_action
    # The planner's state includes the last 2 actions.
    planner = UCTPlanner(env.spec, history=2, seed=0)
    planner.set_model(snap, 1)
    planner.plan(s, max_rollouts=100, history=[0, 1])
    assert planner._states.shape[1] == env.spec.dim + 2  # noqa: SLF001
    assert planner.rollouts_from(s, [0, 1]) == 100
    assert planner.rollouts_from(s, [1, 0]) == 0
    with pytest.raises(ValueError, match="history"):
        UCTPlanner(env.spec, history=0).set_model(snap, 1)


def test_uct_core_nstates_and_history_options() -> None:
    from services.agents import make_learner, make_planner, resolve
    from services.learner.texplore_agent import TexploreOptions
    from services.planner.uct_core import UCTOptions
    from shared.config import Config, LearnerConfig, PlannerConfig
    from shared.options import parse

    car = make_env("carvel", None, 0).spec
    core = make_planner(car, PlannerConfig(algorithm="uct"), budget_rollouts=5)
    assert core.nstates == [10, 48, 4, 10]  # the description's bins; target_vel is discrete
    core = make_planner(car, PlannerConfig(algorithm="uct", options={"nstates": "5,6,7,8"}), 5)
    assert core.planner.nstates == [5, 6, 7, 8]
    assert parse(UCTOptions, {"nstates": 20}, "planner.options", "uct").nstates == 20
    with pytest.raises(ValueError, match="nstates"):
        make_planner(car, PlannerConfig(algorithm="uct", options={"nstates": [1, 2]}), 5)
    rooms = make_env("tworooms", {"delay": "2"}, 0).spec

    def config(lh: int | None, ph: int | None) -> Config:
        return Config(learner=LearnerConfig(agent="texplore",
                                            options={} if lh is None else {"history": lh}),
                      planner=PlannerConfig(algorithm="uct",
                                            options={} if ph is None else {"history": ph}))

    resolve(config(2, 2), rooms)
    resolve(config(None, None), rooms)
    with pytest.raises(ValueError, match="must be equal"):
        resolve(config(2, None), rooms)
    agent = make_learner(rooms, LearnerConfig(agent="texplore", options={"history": 2}))
    core = make_planner(rooms, PlannerConfig(algorithm="uct", options={"history": 0}), 5)
    with pytest.raises(ValueError, match="planner.options.history is 0"):
        core.load_model(agent.snapshot())
    make_planner(rooms, PlannerConfig(algorithm="uct", options={"history": 2}), 5).load_model(
        agent.snapshot())
    told = parse(TexploreOptions, {"m5": "none", "continuous_reward": "yes"},
                 "learner.options", "texplore")
    assert (told.m5, told.continuous_reward) == ("none", True)
    with pytest.raises(ValueError, match="m5"):
        parse(TexploreOptions, {"m5": "sometimes"}, "learner.options", "texplore")


def test_a_real_valued_reward_in_the_description_gets_an_m5_forest() -> None:
    from services.agents import make_learner
    from services.env.registry import make_env
    from services.env.sdk import describe
    from shared.config import LearnerConfig

    car = make_env("carvel", None, 0).spec
    assert car.reward_continuous
    assert make_learner(car, LearnerConfig(agent="texplore")).model.continuous_reward
    told = LearnerConfig(agent="texplore", options={"continuous_reward": False})
    assert not make_learner(car, told).model.continuous_reward
    taxi = make_env("taxi", None, 0).spec
    assert not make_learner(taxi, LearnerConfig(agent="texplore")).model.continuous_reward
    mine = describe("mine", actions=2, features={"v": (0.0, 1.0)}, reward=(-1.0, 0.0),
                    discrete=False, reward_continuous=True)
    assert mine.reward_continuous and not describe(
        "mine", actions=2, features={"v": (0.0, 1.0)}, reward=(-1.0, 0.0)).reward_continuous
