"""A user's own environment written with rtmba's env SDK (docs/own-env.md walks through it).

A delivery robot on a corridor of ``length`` cells: it starts in cell 0 empty-handed,
must pick up a parcel at the last cell and bring it back to cell 0. Actions: left, right,
pick, drop. Every step costs -1; dropping the parcel at cell 0 earns +10 and ends the
task. With ``slip`` > 0 a move fails (the robot stays) with that probability.

Run it on its own bus, or in a whole run::

    rtmba run --env examples.my_env:make --env-opt length=4 --episodes 20 --rollouts 1
    rtmba env serve examples.my_env:make --connect tcp/127.0.0.1:7447 --run demo
    python examples/my_env.py --connect tcp/127.0.0.1:7447 --run demo   # serve() in Python
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from services.env.sdk import Environment, EnvSpec, Transition, describe, serve

LEFT, RIGHT, PICK, DROP = range(4)


class DeliveryCorridor(Environment):
    def __init__(self, length: int = 5, slip: float = 0.0, seed: int | None = None) -> None:
        if length < 2:
            raise ValueError(f"length must be at least 2, got {length}")
        if not 0.0 <= slip < 1.0:
            raise ValueError(f"slip must be in [0, 1), got {slip}")
        self.length, self.slip = length, slip
        self.rng = np.random.default_rng(seed)
        self._spec = describe(
            "delivery-corridor",
            actions=["left", "right", "pick", "drop"],
            features={"cell": (0, length - 1), "loaded": (0, 1)},  # both integer-valued
            reward=(-1, 10),
            stochastic=slip > 0,
        )
        self.cell, self.loaded = 0, 0

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def _state(self) -> np.ndarray:
        return np.array([self.cell, self.loaded], dtype=np.float64)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.cell, self.loaded = 0, 0
        return self._state(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        moved = self.rng.random() >= self.slip
        if action == LEFT and moved:
            self.cell = max(0, self.cell - 1)
        elif action == RIGHT and moved:
            self.cell = min(self.length - 1, self.cell + 1)
        elif action == PICK and self.cell == self.length - 1:
            self.loaded = 1
        elif action == DROP and self.loaded:
            self.loaded = 0
            if self.cell == 0:
                return self._state(), 10.0, True, False, {}
        # terminated=False, truncated=False: the env service applies the step cap.
        return self._state(), -1.0, False, False, {}

    def seed_experiences(self) -> list[Transition]:
        """A hint from a human: dropping the parcel at home ends the task with +10."""
        return [Transition(np.array([0.0, 1.0]), DROP, 10.0, np.array([0.0, 0.0]), True)]


def make(length: int = 5, slip: float = 0.0, seed: int | None = None) -> DeliveryCorridor:
    """The factory ``rtmba run --env examples.my_env:make`` calls; ``--env-opt length=4``
    arrives here as ``length=4`` (typed by the annotation), ``seed`` from ``--seed``."""
    return DeliveryCorridor(length=length, slip=slip, seed=seed)


def main() -> None:
    parser = argparse.ArgumentParser(description="serve the delivery corridor on the bus")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--run", default="demo")
    parser.add_argument("--length", type=int, default=5)
    parser.add_argument("--mode", choices=["lockstep", "free"], default="lockstep")
    parser.add_argument("--episodes", type=int)
    parser.add_argument("--max-steps", type=int, default=100)
    parser.add_argument("--run-dir", help="where episodes.csv and metrics go (optional)")
    args = parser.parse_args()
    serve(make(length=args.length), run=args.run, connect=args.connect, mode=args.mode,
          episodes=args.episodes, max_steps=args.max_steps, run_dir=args.run_dir)


if __name__ == "__main__":
    main()
