"""Gaussian-process costs for GP-RMAX's model: a fit with the hyperparameter search, the
cheaper updates without it, and predictions on 1,000 test points.

For 2-D and 4-D inputs in [-1, 1]^D and 100, 300 and 1,000 training points of a smooth
synthetic target it reports (median over ``--repeats``, seconds):

- ``fit_s``: ``fit`` with the search (the default start and ``--restarts`` random ones);
- ``add_one_s`` / ``add_ten_s``: ``add_data`` of 1 / 10 new points (the factor grows by a
  block, the hyperparameters stay);
- ``refactor_s``: factoring all the points afresh at fixed hyperparameters (what
  ``add_data`` saves);
- ``predict_s``: mean and variance at 1,000 test points; ``predict_mean_s`` the mean alone;
- ``rmse`` at those points and the fitted length-scales, as a check that the fit is sound.

Prints one JSON object. ``--blas-threads N`` sets OpenBLAS's threads before numpy loads
(on a small shared machine one thread is faster: see SMALL_INVERSE in
services/learner/gp/regression.py).

    python benchmarks/gp_update_time.py --repeats 3 --blas-threads 1
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from statistics import median
from typing import Any


def parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--restarts", type=int, default=2)
    parser.add_argument("--kind", default="ard", choices=["isotropic", "ard", "lowrank"])
    parser.add_argument("--sizes", default="100,300,1000")
    parser.add_argument("--dims", default="2,4")
    parser.add_argument("--blas-threads", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args()


ARGS = parse()
if ARGS.blas_threads is not None:  # must precede numpy's (and scipy's) loading of OpenBLAS
    os.environ["OPENBLAS_NUM_THREADS"] = str(ARGS.blas_threads)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.learner.gp import GaussianProcess  # noqa: E402

TEST_POINTS = 1000


def target(x: np.ndarray) -> np.ndarray:
    """A smooth function of every input (the last one weakly)."""
    return np.sin(3 * x[:, 0]) * np.cos(2 * x[:, 1]) + 0.3 * x[:, -1] ** 2


def timed(action: Callable[[], object]) -> float:
    start = time.perf_counter()
    action()
    return time.perf_counter() - start


def measure(dim: int, n: int, repeat: int) -> dict[str, Any]:
    rng = np.random.default_rng([ARGS.seed, dim, n, repeat])
    lows, highs = -np.ones(dim), np.ones(dim)
    x = rng.uniform(lows, highs, size=(n, dim))
    extra = rng.uniform(lows, highs, size=(ARGS.repeats * 11, dim))
    test = rng.uniform(lows, highs, size=(TEST_POINTS, dim))
    gp = GaussianProcess(ARGS.kind, dim, lows, highs, seed=repeat)
    fit_s = timed(lambda: gp.fit(x, target(x), restarts=ARGS.restarts))
    mean, _ = gp.predict(test)
    rmse = float(np.sqrt(np.mean((mean - target(test)) ** 2)))
    scales = gp.length_scales().tolist()
    predict_s = timed(lambda: gp.predict(test))
    predict_mean_s = timed(lambda: gp.predict(test, return_var=False))
    refactor_s = timed(lambda: gp.set_params(gp.params))
    one = extra[repeat * 11: repeat * 11 + 1]
    ten = extra[repeat * 11 + 1: repeat * 11 + 11]
    add_one_s = timed(lambda: gp.add_data(one, target(one)))
    add_ten_s = timed(lambda: gp.add_data(ten, target(ten)))
    return {"fit_s": fit_s, "add_one_s": add_one_s, "add_ten_s": add_ten_s,
            "refactor_s": refactor_s, "predict_s": predict_s, "predict_mean_s": predict_mean_s,
            "rmse": rmse, "length_scales": scales}


def main() -> None:
    results: list[dict[str, Any]] = []
    for dim in (int(d) for d in ARGS.dims.split(",")):
        for n in (int(s) for s in ARGS.sizes.split(",")):
            runs = [measure(dim, n, r) for r in range(ARGS.repeats)]
            row: dict[str, Any] = {"dim": dim, "points": n}
            for key in ("fit_s", "add_one_s", "add_ten_s", "refactor_s", "predict_s",
                        "predict_mean_s", "rmse"):
                row[key] = round(median(run[key] for run in runs), 5)
            row["length_scales"] = [round(v, 3) for v in runs[0]["length_scales"]]
            results.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    print(json.dumps({"kind": ARGS.kind, "restarts": ARGS.restarts, "repeats": ARGS.repeats,
                      "test_points": TEST_POINTS,
                      "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
                      "results": results}, indent=1))


if __name__ == "__main__":
    main()
