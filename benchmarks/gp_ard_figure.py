"""What ARD does to GP-RMAX's uncertainty: a 2-D task where one input is irrelevant.

The task: two continuous features x and y in [0, 1] and two actions. "right" moves x by
a step that depends on x alone (0.05 + 0.03 sin(4 pi x): a floor with two bumps; the wall
at 1 stops it) and leaves y alone; "up" does the same to y. The same random transitions of
"right" (uniform random states) go to GP-RMAX's learner (``GPModelLearner``, its default
options but each refit done whole when asked, as a batch this short would leave the last
unfinished) once with the ARD covariance and once with the isotropic one. Since y never
matters to "right", ARD should give y a length-scale at its bound and an uncertainty map
that is flat along y, which leaves far less of the space to explore than the isotropic
covariance's blobs around each point.

Writes DIR/gp_ard.png (or DIR/NAME with ``--name``): the uncertainty c(x, y) of "right"
on the grid for both covariances, the training inputs marked. Prints one JSON object: per
covariance the length-scales of the process of x's change (over x and over y, shares of
the box), the mean absolute change of c between neighbouring nodes along y and along x,
the share of the grid with c < 0.5, the largest c, and the share the planner treats as
known (the learner publishes 0 there: c at or below its ``known_uncertainty``). The map is
the processes' normalised uncertainty itself, before that floor.

    python benchmarks/gp_ard_figure.py --out docs/results --name 2026-12-17-gp-ard.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Literal

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as every rtmba process runs

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.learner.gp.kernels import LOG_PRECISION_BOUNDS  # noqa: E402
from services.learner.gp_learner import GPModelLearner, GPOptions  # noqa: E402
from shared.description import EnvSpec, FeatureSpec, RewardModel  # noqa: E402
from shared.transition import Transition  # noqa: E402

RIGHT, UP = 0, 1
Kind = Literal["isotropic", "ard", "lowrank"]
KERNELS: tuple[Kind, ...] = ("ard", "isotropic")
# The longest length-scale the hyperparameter search allows (a share of the input's range).
LENGTH_SCALE_BOUND = float(np.exp(-0.5 * LOG_PRECISION_BOUNDS[0]))
HALF = 0.5  # the share of the grid reported is where c is below this


def plane_spec() -> EnvSpec:
    """The 2-D task's description; the reward is declared so the learner fits the motion
    alone (only the features' processes make the model uncertain)."""
    return EnvSpec(name="ard-plane", num_actions=2, action_names=("right", "up"),
                   features=(FeatureSpec(name="x", min=0.0, max=1.0, discrete=False),
                             FeatureSpec(name="y", min=0.0, max=1.0, discrete=False)),
                   reward_min=-1.0, reward_max=0.0, stochastic=False, episodic=False,
                   reward_model=RewardModel(reward="-1"))


def move(state: np.ndarray, action: int) -> np.ndarray:
    """The deterministic dynamics: the moved coordinate's step depends on it alone."""
    axis = 0 if action == RIGHT else 1
    nxt = state.copy()
    nxt[axis] = min(1.0, state[axis] + 0.05 + 0.03 * np.sin(4 * np.pi * state[axis]))
    return nxt


def random_transitions(count: int, seed: int) -> list[Transition]:
    """``count`` transitions of "right" from uniformly random states."""
    rng = np.random.default_rng(seed)
    states = rng.uniform(0.0, 1.0, size=(count, 2))
    return [Transition(s, RIGHT, -1.0, move(s, RIGHT), False) for s in states]


def variation(c: np.ndarray) -> tuple[float, float]:
    """Mean absolute change of ``c`` (indexed [x, y]) between neighbouring nodes along y
    (x fixed) and along x (y fixed)."""
    along_y = float(np.mean(np.abs(np.diff(c, axis=1))))
    along_x = float(np.mean(np.abs(np.diff(c, axis=0))))
    return along_y, along_x


def learn(kernel: Kind, transitions: list[Transition], grid_nodes: int, seed: int
          ) -> tuple[GPModelLearner, np.ndarray]:
    """The learner after the transitions, and the processes' uncertainty c of "right" on
    its grid as [x, y]."""
    learner = GPModelLearner(plane_spec(), GPOptions(kernel=kernel, grid_nodes=grid_nodes,
                                                     refit_work=0), seed=seed)
    learner.absorb(transitions)
    counts = tuple(int(n) for n in learner.grid.counts)
    return learner, learner.gp_uncertainty[:, RIGHT].reshape(counts)


def figures(learner: GPModelLearner, c: np.ndarray) -> dict[str, Any]:
    scales = learner.length_scales(RIGHT)[0]  # the process of x's change
    along_y, along_x = variation(c)
    return {"length_scale_x": round(float(scales[0]), 4),
            "length_scale_y": round(float(scales[1]), 4),
            "variation_along_y": round(along_y, 6), "variation_along_x": round(along_x, 6),
            "share_below_half": round(float(np.mean(c < HALF)), 4),
            "share_known": round(float(np.mean(learner.uncertainty()[:, RIGHT] == 0.0)), 4),
            "max_uncertainty": round(float(np.max(c)), 4),
            "points_held": len(learner.inputs[RIGHT]), "skipped": learner.skipped,
            "refits": learner.refits}


def plot(path: Path, maps: dict[str, np.ndarray], learners: dict[str, GPModelLearner],
         results: dict[str, dict[str, Any]], transitions: list[Transition]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(maps), figsize=(5.2 * len(maps), 4.4))
    seen = np.array([t.s for t in transitions])
    for ax, (kernel, c) in zip(np.atleast_1d(axes), maps.items(), strict=True):
        image = ax.imshow(c.T, origin="lower", extent=(0.0, 1.0, 0.0, 1.0), vmin=0.0,
                          vmax=1.0, cmap="viridis", aspect="equal")
        held = np.array(learners[kernel].inputs[RIGHT])
        ax.scatter(seen[:, 0], seen[:, 1], s=40, facecolors="none", edgecolors="white",
                   linewidths=1.2, label="skipped (already predicted)")
        ax.scatter(held[:, 0], held[:, 1], s=18, c="white", edgecolors="black",
                   linewidths=0.6, label="training input")
        r = results[kernel]
        ax.set_title(f"{kernel}: length-scales x {r['length_scale_x']:.3g}, "
                     f"y {r['length_scale_y']:.3g}", fontsize=10)
        ax.set_xlabel("x (the feature \"right\" moves)")
        ax.set_ylabel("y")
        fig.colorbar(image, ax=ax, label="uncertainty c of \"right\"")
    np.atleast_1d(axes)[0].legend(loc="lower left", fontsize=7, framealpha=0.6)
    fig.suptitle(f"GP-RMAX's uncertainty after {len(transitions)} transitions of \"right\"",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def run(out: Path, transitions: int = 20, grid_nodes: int = 10_000, seed: int = 0,
        name: str = "gp_ard.png") -> dict[str, Any]:
    """Learn with each covariance, write ``out``/``name``, return the figures."""
    out.mkdir(parents=True, exist_ok=True)
    data = random_transitions(transitions, seed)
    learners: dict[str, GPModelLearner] = {}
    maps: dict[str, np.ndarray] = {}
    results: dict[str, dict[str, Any]] = {}
    for kernel in KERNELS:
        learners[kernel], maps[kernel] = learn(kernel, data, grid_nodes, seed)
        results[kernel] = figures(learners[kernel], maps[kernel])
    path = out / name
    plot(path, maps, learners, results, data)
    grid = learners[KERNELS[0]].grid
    return {"transitions": transitions, "seed": seed,
            "grid": [int(n) for n in grid.counts],
            "length_scale_bound": round(LENGTH_SCALE_BOUND, 4),
            "kernels": results, "figure": str(path)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for gp_ard.png")
    parser.add_argument("--transitions", type=int, default=20)
    parser.add_argument("--grid-nodes", type=int, default=10_000,
                        help="the grid's node budget (10,000: 100 x 100)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--name", default="gp_ard.png", help="the figure's file name")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.out, args.transitions, args.grid_nodes, args.seed, args.name),
                     indent=1))


if __name__ == "__main__":
    main()
