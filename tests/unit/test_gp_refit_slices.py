"""GP-RMAX's refits spread over updates: the stepped search, the node updates that follow
a point in and the oldest out, and the learner's slices of counted work."""

from __future__ import annotations

import gc
import threading

import numpy as np
import pytest
from scipy.optimize import minimize

from services.learner.gp import (
    GaussianProcess,
    GPNumericalError,
    GridPoints,
    SteppedSearch,
    minimise,
)
from services.learner.gp.refit import evaluation_work
from services.learner.gp_learner import GPModelLearner, GPOptions
from shared.description import EnvSpec, FeatureSpec, RewardModel
from shared.snapshots.grid_model import GridModel
from shared.transition import Transition

SEARCH_THREAD = "gp-hyperparameter-search"
BOUNDS = [(-2.0, 2.0), (-2.0, 2.0)]


def bowl(p: np.ndarray) -> tuple[float, np.ndarray]:
    """(p0 - 3)^2 + 2 (p1 + 0.5)^2: the box's minimum is at (2, -0.5)."""
    return float((p[0] - 3) ** 2 + 2 * (p[1] + 0.5) ** 2), np.array([2 * (p[0] - 3),
                                                                      4 * (p[1] + 0.5)])


def search_threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name == SEARCH_THREAD and t.is_alive()}


def recorded(seen: list[np.ndarray], fail_first: bool = False):  # noqa: ANN201
    calls = [0]

    def objective(p: np.ndarray) -> tuple[float, np.ndarray]:
        seen.append(p.copy())
        calls[0] += 1
        if fail_first and calls[0] == 1:
            raise GPNumericalError("not positive definite")
        return bowl(p)
    return objective


def test_the_stepped_search_evaluates_where_the_whole_one_does() -> None:
    starts = [np.zeros(2), np.array([1.5, 1.5])]
    whole_points: list[np.ndarray] = []
    whole = minimise(recorded(whole_points), starts, BOUNDS, 50)
    stepped_points: list[np.ndarray] = []
    search = SteppedSearch(recorded(stepped_points), starts, BOUNDS, 50)
    slices = []
    while not search.finished:
        slices.append(search.run(3))
        assert len(stepped_points) == sum(slices)  # only while the caller waits
    assert search.result is not None
    np.testing.assert_array_equal(search.result, whole)
    np.testing.assert_allclose(whole, [2.0, -0.5], atol=1e-6)
    assert search.evaluations == len(whole_points) == sum(slices)
    assert max(slices) == 3 and all(0 < n <= 3 for n in slices)
    assert all(np.array_equal(a, b) for a, b in zip(stepped_points, whole_points, strict=True))


def test_a_failed_evaluation_abandons_that_start_only() -> None:
    seen: list[np.ndarray] = []
    search = SteppedSearch(recorded(seen, fail_first=True), [np.zeros(2), np.ones(2)],
                           BOUNDS, 50)
    while not search.finished:
        search.run(1)
    assert search.result is not None and np.allclose(search.result, [2.0, -0.5], atol=1e-6)
    assert np.array_equal(seen[1], np.ones(2))  # the second start, right after the failure
    every = SteppedSearch(recorded([], fail_first=True), [np.zeros(2)], BOUNDS, 50)
    assert every.run(5) == 1 and every.finished and every.result is None
    assert "not positive definite" in every.error


def test_a_dropped_search_stops_its_thread() -> None:
    before = search_threads()
    search = SteppedSearch(bowl, [np.zeros(2)], BOUNDS, 50)
    assert search.run(1) == 1  # mid-search: the worker waits for more evaluations
    (worker,) = search_threads() - before
    del search
    gc.collect()
    assert not worker.is_alive()


def test_the_oldest_point_out_moves_the_nodes_as_a_fresh_prediction() -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, size=(10, 2))
    y = np.sin(4 * x[:, 0]) + x[:, 1]
    grid = GridPoints.from_axes([np.linspace(0, 1, 7), np.linspace(0, 1, 5)])
    gp = GaussianProcess("ard", 2, seed=0)
    gp.fit(x, y, restarts=0)
    _, var = gp.predict(grid)
    mean, var = gp.drop_oldest_tracking(grid, var)
    fresh_mean, fresh_var = gp.predict(grid)  # gp now holds the last 9
    assert gp.num_points == 9
    np.testing.assert_allclose(mean, fresh_mean, atol=1e-9)
    np.testing.assert_allclose(var, fresh_var, atol=1e-9)
    other = GaussianProcess("ard", 2, seed=0)
    other.fit(x, y, restarts=0)
    other.condition_on(x[1:], y[1:])  # the same standardisation and hyperparameters
    np.testing.assert_allclose(other.predict(grid)[0], fresh_mean, atol=1e-9)


@pytest.mark.parametrize("kind", ["isotropic", "ard", "lowrank"])
def test_a_grid_gives_what_its_rows_give(kind: str) -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform([0, -1, 2], [1, 1, 4], size=(12, 3))
    gp = GaussianProcess(kind, 3, lows=[0, -1, 2], highs=[1, 1, 4], seed=1)
    gp.fit(x, x[:, 0] * x[:, 2], restarts=0)
    grid = GridPoints.from_axes([np.linspace(0, 1, 3), np.linspace(-1, 1, 4),
                                 np.linspace(2, 4, 5)])
    for got, rows in zip(gp.predict(grid), gp.predict(grid.values), strict=True):
        np.testing.assert_allclose(got, rows, rtol=1e-9, atol=1e-9)
    middle = gp.predict_rows(grid, 7, 41)  # a chunk across the leading axis's blocks
    np.testing.assert_allclose(middle[0], gp.predict(grid.values[7:41])[0], atol=1e-12)
    _, var = gp.predict(grid)
    tracked, _ = gp.add_point_tracking([0.5, 0.0, 3.0], 1.0, grid, var[:10], count=10)
    np.testing.assert_allclose(tracked, gp.predict(grid.values[:10])[0], atol=1e-9)


# -- the learner --------------------------------------------------------------------------

def line_spec() -> EnvSpec:
    return EnvSpec(name="line", num_actions=2,
                   features=(FeatureSpec(name="x", min=0, max=1, discrete=False),
                             FeatureSpec(name="y", min=0, max=1, discrete=False)),
                   reward_min=-1, reward_max=0,
                   reward_model=RewardModel(reward="where(y[0] >= 0.95, 0, -1)",
                                            terminal="y[0] >= 0.95"))


def moves(n: int, action: int, seed: int) -> list[Transition]:
    """Action 0 moves x by 0.05 + 0.1 x, action 1 by -0.1; y is inert."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = rng.uniform(0.1, 0.9, size=2)
        step = 0.05 + 0.1 * s[0] if action == 0 else -0.1
        out.append(Transition(s, action, -1.0, s + np.array([step, 0.0]), False))
    return out


def learner(**opts: object) -> GPModelLearner:
    return GPModelLearner(line_spec(), GPOptions(grid_nodes=121, skip_error=0.0,
                                                 **opts),  # type: ignore[arg-type]
                          seed=1)


def feed(gp: GPModelLearner, batch: list[Transition]) -> None:
    for t in batch:
        gp.absorb([t])


def test_a_sliced_refit_chooses_the_hyperparameters_of_the_whole_one() -> None:
    first = moves(8, 0, seed=0)
    whole, sliced = learner(refit_work=0), learner(refit_work=1)  # 1: one step a call
    feed(whole, first)
    feed(sliced, first)
    assert whole.refits_done == 1 and sliced.refitting_action == 0
    for t in moves(2_000, 1, seed=1):  # other experiences carry the slices
        if sliced.refits_done:
            break
        sliced.absorb([t])
    record = sliced.finished_refits[0]
    assert (record.action, record.points) == (0, 8) and record.slices > 100
    # the same data and starts give the same evaluations: the same hyperparameters, also
    # those of a process fitted whole on those 8 points
    direct = GaussianProcess("ard", 2, lows=[0, 0], highs=[1, 1], seed=1 * 1_000,
                             min_length_scale=0.1)
    direct.fit(np.array([t.s for t in first]),
               np.array([t.s2[0] - t.s[0] for t in first]), restarts=1)
    for a, b in zip(whole.processes[0], sliced.processes[0], strict=True):
        np.testing.assert_allclose(a.params, b.params, rtol=1e-12)
    np.testing.assert_allclose(sliced.processes[0][0].params, direct.params, rtol=1e-12)


@pytest.mark.parametrize(("max_points", "budget"), [(300, 400_000), (12, 60_000)])
def test_points_that_arrive_during_a_refit_are_held_after_it(max_points: int,
                                                              budget: int) -> None:
    # one evaluation, or a chunk of nodes, per experience; with 12 points at most the
    # oldest go as new ones come, during the search and during the nodes' predictions
    gp = learner(refit_work=budget, max_points=max_points)
    data = moves(1_000, 0, seed=3)
    feed(gp, data[:8])
    assert gp.refitting_action == 0
    during = 8
    while gp.refits_done == 0 and during < len(data):
        feed(gp, [data[during]])
        during += 1
    assert gp.refits_done == 1 and during > 8 + 1
    record = gp.finished_refits[0]
    assert record.points == 8 and record.chunks > 2 * 2  # several chunks per process
    for i, process in enumerate(gp.processes[0]):
        assert process.num_points == min(during, max_points)
        np.testing.assert_array_equal(process.predict(gp.inputs[0][-1][None, :])[0],
                                      process.predict(np.array(gp.inputs[0])[-1:])[0])
        mean, var = process.predict(gp.nodes)  # what the nodes must show: all points held
        np.testing.assert_allclose(gp.node_mean[0][i], mean, atol=1e-8)
        np.testing.assert_allclose(gp.node_var[0][i], var, atol=1e-8)


def test_no_update_does_more_than_its_slice() -> None:
    budget = 3 * evaluation_work(8)  # three evaluations at 8 points, fewer beyond
    gp = learner(refit_work=budget)
    deltas = []
    for t in moves(40, 0, seed=4) + moves(300, 1, seed=5):
        job = gp.refitting
        before = (0, 0, 0) if job is None else (job.evaluations, job.chunks, job.steps)
        gp.absorb([t])
        after_job = job if job is not None else gp.refitting
        if after_job is None:
            continue
        if job is None:
            before = (0, 0, 0)
        now = (after_job.evaluations, after_job.chunks, after_job.steps)
        deltas.append(tuple(n - b for n, b in zip(now, before, strict=True)))
        # one step may go beyond: an evaluation on many points (later refits of action 1)
        largest = max(len(points) for points in gp.inputs)
        assert gp.last_slice_work <= max(budget, evaluation_work(largest))
    evaluations = [d[0] for d in deltas]
    assert max(evaluations) == 3 and all(d[2] >= 1 for d in deltas)
    assert gp.refits_done >= 3
    assert all(r.work <= r.slices * budget for r in gp.finished_refits if r.points <= 40)


def test_the_same_seed_gives_the_same_snapshots() -> None:
    data = [t for pair in zip(moves(150, 0, seed=6), moves(150, 1, seed=7), strict=True)
            for t in pair]
    runs = []
    for _ in range(2):
        gp = learner()
        snapshots = []
        for k, t in enumerate(data):
            gp.absorb([t])
            if k % 25 == 24:
                snapshots.append(GridModel.from_dict(gp.snapshot()))
        runs.append((snapshots, list(gp.finished_refits)))
    assert runs[0][1] == runs[1][1] and len(runs[0][1]) >= 4
    for a, b in zip(runs[0][0], runs[1][0], strict=True):
        for field in ("next_states", "reward", "terminal", "uncertainty"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_a_learner_dropped_during_a_refit_leaves_no_thread() -> None:
    before = search_threads()
    gp = learner(refit_work=1)
    feed(gp, moves(9, 0, seed=8))
    assert gp.refitting is not None
    (worker,) = search_threads() - before
    gp.close()
    assert not worker.is_alive() and gp.refitting is None
    again = learner(refit_work=1)
    feed(again, moves(9, 0, seed=8))
    (worker,) = search_threads() - before
    del again
    gc.collect()
    assert not worker.is_alive()


def test_scipy_minimize_is_what_minimise_runs() -> None:
    result = minimize(bowl, np.zeros(2), jac=True, method="L-BFGS-B", bounds=BOUNDS,
                      options={"maxiter": 50})
    np.testing.assert_array_equal(minimise(bowl, [np.zeros(2)], BOUNDS, 50), result.x)
