"""benchmarks/gp_ard_figure.py and benchmarks/gp_learner_time.py on tiny cases."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks.gp_ard_figure import RIGHT, UP, move, random_transitions, run, variation
from benchmarks.gp_learner_time import measure, summary, timed_updates
from benchmarks.gp_learner_time import random_transitions as env_transitions
from services.env.registry import make_env
from services.learner.gp_learner import FIRST_REFIT, GPModelLearner, GPOptions


def test_right_moves_x_by_a_step_of_x_alone_and_stops_at_the_wall() -> None:
    assert move(np.array([0.5, 0.3]), RIGHT) == pytest.approx([0.55, 0.3])  # sin(2 pi) = 0
    assert move(np.array([0.125, 0.9]), RIGHT) == pytest.approx([0.205, 0.9])  # sin(pi/2)
    assert move(np.array([0.99, 0.2]), RIGHT) == pytest.approx([1.0, 0.2])
    assert move(np.array([0.3, 0.5]), UP) == pytest.approx([0.3, 0.55])
    assert all(t.a == RIGHT for t in random_transitions(5, seed=3))


def test_variation_is_the_mean_step_between_neighbours_along_each_axis() -> None:
    c = np.array([[0.0, 0.5, 1.0],   # x = 0: along y steps of 0.5
                  [0.0, 0.0, 0.0]])  # x = 1: flat
    along_y, along_x = variation(c)
    assert along_y == pytest.approx(0.25)  # (0.5 + 0.5 + 0 + 0) / 4
    assert along_x == pytest.approx(0.5)  # (0 + 0.5 + 1) / 3


def test_ard_finds_y_irrelevant_and_its_map_is_flat_along_y(tmp_path: Path) -> None:
    result = run(tmp_path, transitions=20, grid_nodes=400, seed=0)
    assert (tmp_path / "gp_ard.png").stat().st_size > 10_000
    assert result["grid"] == [19, 19]  # odd counts: a node at each range's middle
    ard, iso = result["kernels"]["ard"], result["kernels"]["isotropic"]
    assert ard["length_scale_y"] > 5 * ard["length_scale_x"]
    assert ard["length_scale_y"] == pytest.approx(result["length_scale_bound"], rel=0.01)
    assert ard["variation_along_y"] < 1e-3 < iso["variation_along_y"]
    assert iso["length_scale_x"] == pytest.approx(iso["length_scale_y"])
    assert ard["share_below_half"] > iso["share_below_half"]


def test_summary_gives_the_median_p90_and_p99_in_milliseconds() -> None:
    assert summary([0.003, 0.001, 0.002]) == {"count": 3, "median_ms": 2.0, "p90_ms": 2.8,
                                              "p99_ms": 2.98, "max_ms": 3.0}
    assert summary([]) == {"count": 0, "median_ms": None, "p90_ms": None, "p99_ms": None,
                           "max_ms": None}


def test_the_update_that_reaches_the_first_refit_starts_its_slices() -> None:
    spec = make_env("mountaincar", None, 0).spec
    learner = GPModelLearner(spec, GPOptions(skip_error=0.0), seed=0)
    pushes = [t for t in env_transitions("mountaincar", 200, seed=1) if t.a == 0]
    learner.absorb(pushes[:FIRST_REFIT - 2])
    timing = timed_updates(learner, pushes[FIRST_REFIT - 2:FIRST_REFIT + 1])
    # an add, then the refit asked for and sliced in this call and the next
    assert (timing["slice"]["count"], timing["add"]["count"], timing["skip"]["count"]) \
        == (2, 1, 0)
    assert timing["all"]["count"] == timing["all_cpu"]["count"] == 3
    learner.close()


def test_every_experience_is_held_without_the_skip_rule() -> None:
    result = measure("mountaincar", [10, 30], updates=4, max_points=1000)
    assert result["grid_nodes"] == 49 * 49 and result["skip_error"] == 0.0
    rows = result["checkpoints"]
    assert [row["experiences"] for row in rows] == [10, 30]
    assert [row["points_held"] for row in rows] == [10, 30]
    assert result["every_call"]["all"]["count"] == 30 + 4
    refits = result["refits"]
    assert refits and all(r["calls"] >= 1 and r["total_ms"] > 0 for r in refits)
    assert all(r["points"] >= 8 for r in refits)
    for row in rows:
        kinds = (row["slice"]["count"], row["add"]["count"], row["skip"]["count"])
        assert sum(kinds) == 4 and row["skip"]["count"] == 0
        # next states (2), reward, end and uncertainty: 5 float64 arrays per node and action
        assert row["snapshot_bytes"] > 49 * 49 * 3 * 5 * 8
        assert row["all"]["median_ms"] > 0 and math.isfinite(row["all"]["p90_ms"])
