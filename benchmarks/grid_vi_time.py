"""Grid value iteration time: one sweep and a full solve on 2-D and 4-D grids.

Synthetic smooth dynamics stand in for a learned model: on 2-D grids Mountain Car's
equations (3 actions; -1 a step, the episode ends at x >= 0.5); on 4-D grids two coupled,
damped pendulums (angles and velocities; 3 actions push the first joint, 9 push both),
rewarded by cos q1 + cos q2 - 2, uncertain (c up to 1) where the first angle is far from
rest. Each grid: the time to find the successor cells once, the median time of one
Gauss-Seidel sweep, and the sweeps (and seconds) a solve from V_MAX takes to change by less
than ``--tol``, stopped after ``--cap-s`` seconds. With ``--hold`` values above 1 each
grid is measured again with the held backup (the planner's ``hold``: an action followed
for up to that many steps, until the state crosses a node spacing): the successors' time
then includes following the model, and the mean steps held is given. Prints one JSON
object.

    python benchmarks/grid_vi_time.py --gamma 0.99 --tol 1e-6 --cap-s 60 --hold 1 64
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.planner.grid_vi import GridBackup  # noqa: E402
from shared.grid import Grid  # noqa: E402

Model = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def mountain_car(grid: Grid) -> Model:
    x, v = grid.nodes().T
    force = np.array([-1.0, 0.0, 1.0])
    v2 = np.clip(v[:, None] + 0.001 * force[None, :] - 0.0025 * np.cos(3 * x)[:, None],
                 -0.07, 0.07)
    x2 = np.clip(x[:, None] + v2, -1.2, 0.6)
    succ = np.stack([x2, v2], axis=-1)
    done = (x2 >= 0.5).astype(np.float64)
    return succ, np.full(x2.shape, -1.0), done, np.zeros(x2.shape)


def pendulums(grid: Grid, actions: int, dt: float = 0.1) -> Model:
    q1, q2, w1, w2 = grid.nodes().T
    push = np.array([-1.0, 0.0, 1.0])
    u1, u2 = (push, np.zeros(3)) if actions == 3 else (np.repeat(push, 3), np.tile(push, 3))
    coupling = 0.3 * np.sin(q2 - q1)
    a1 = (-np.sin(q1) - 0.1 * w1 + coupling)[:, None] + u1[None, :]
    a2 = (-np.sin(q2) - 0.1 * w2 - coupling)[:, None] + u2[None, :]
    nw1, nw2 = w1[:, None] + dt * a1, w2[:, None] + dt * a2
    succ = np.stack([q1[:, None] + dt * nw1, q2[:, None] + dt * nw2, nw1, nw2], axis=-1)
    reward = np.repeat((np.cos(q1) + np.cos(q2) - 2.0)[:, None], actions, axis=1)
    unc = np.repeat(np.clip(np.abs(q1) / np.pi * 2.0 - 1.0, 0.0, 1.0)[:, None], actions, axis=1)
    return succ, reward, np.zeros(reward.shape), unc


def measure(name: str, grid: Grid, model: Model, gamma: float, v_max: float, tol: float,
            cap_s: float, hold: int = 1) -> dict[str, object]:
    t0 = time.perf_counter()
    backup = GridBackup(grid, *model, gamma=gamma, v_max=v_max, hold=hold)
    precompute = time.perf_counter() - t0
    q = backup.initial()
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        backup.sweep(q, tol=0.0, max_sweeps=1)
        times.append(time.perf_counter() - t0)
    q = backup.initial()
    sweeps, residual, t0 = 0, float("inf"), time.perf_counter()
    while residual >= tol and time.perf_counter() - t0 < cap_s:
        done, residual = backup.sweep(q, tol=tol, max_sweeps=10)
        sweeps += done
    solve = time.perf_counter() - t0
    converged = residual < tol
    return {
        "dynamics": name, "counts": grid.counts.tolist(), "nodes": grid.size,
        "actions": backup.num_actions, "hold": hold,
        "mean_steps_held": round(float(backup.steps.mean()), 2),
        "precompute_ms": round(precompute * 1e3, 2),
        "sweep_ms": round(float(np.median(times)) * 1e3, 3),
        "sweeps": sweeps, "converged": converged, "residual": residual,
        "solve_s": round(solve, 3),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tol", type=float, default=1e-6)
    p.add_argument("--cap-s", type=float, default=60.0, help="seconds a solve may take")
    p.add_argument("--sizes-2d", type=int, nargs="*", default=[50, 100])
    p.add_argument("--sizes-4d", type=int, nargs="*", default=[10, 15, 20])
    p.add_argument("--hold", type=int, nargs="*", default=[1],
                   help="the planner's hold values to measure (1: the one-step backup)")
    args = p.parse_args()
    if any(h < 1 for h in args.hold):
        p.error("--hold values must be at least 1")
    # Compile (or load numba's cache) on a tiny grid so no figure includes it.
    t0 = time.perf_counter()
    tiny = Grid([-1.2, -0.07], [0.6, 0.07], [3, 3])
    for hold in sorted(set(args.hold) | {1}):
        measure("compile", tiny, mountain_car(tiny), args.gamma, 0.0, args.tol, 1.0, hold)
    compile_s = time.perf_counter() - t0
    rows = []
    for n in args.sizes_2d:
        grid = Grid([-1.2, -0.07], [0.6, 0.07], [n, n])
        for hold in args.hold:
            rows.append(measure("mountain_car", grid, mountain_car(grid), args.gamma, 0.0,
                                args.tol, args.cap_s, hold))
    for n in args.sizes_4d:
        grid = Grid([-np.pi, -np.pi, -4.0, -4.0], [np.pi, np.pi, 4.0, 4.0], [n] * 4)
        for actions in (3, 9):
            for hold in args.hold:
                rows.append(measure("pendulums", grid, pendulums(grid, actions), args.gamma,
                                    0.0, args.tol, args.cap_s, hold))
    print(json.dumps({"gamma": args.gamma, "tol": args.tol, "cap_s": args.cap_s,
                      "compile_or_cache_s": round(compile_s, 2), "grids": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
