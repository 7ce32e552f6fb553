"""A tabular model as flat numpy arrays: what an R-Max learner publishes and a value
iteration planner solves.

Rows of ``states`` are the states seen; a (row, action) pair is either known, with a mean
reward, a termination probability and a sparse successor list, or unknown (worth qmax to an
optimistic planner; its reward, terminal and successors are meaningless and kept at 0/none).

``trans_prob`` is the joint probability of (not terminating, that successor), so for every
known pair ``terminal + sum(trans_prob) == 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

PROB_TOL = 1e-6

_ARRAYS: dict[str, tuple[type, int]] = {
    # name: (dtype, ndim)
    "states": (np.float64, 2),
    "known": (np.bool_, 2),
    "reward": (np.float64, 2),
    "terminal": (np.float64, 2),
    "trans_src": (np.int64, 1),
    "trans_action": (np.int64, 1),
    "trans_dst": (np.int64, 1),
    "trans_prob": (np.float64, 1),
}


def state_key(state: Any) -> bytes:
    """Hashable key of a state: its float64 bytes (+0.0 folds -0.0 into 0.0)."""
    return (np.asarray(state, dtype=np.float64).ravel() + 0.0).tobytes()


@dataclass
class TabularModel:
    states: np.ndarray  # (n, d) float64, unique
    known: np.ndarray  # (n, A) bool
    reward: np.ndarray  # (n, A) float64
    terminal: np.ndarray  # (n, A) float64
    trans_src: np.ndarray  # (k,) int64 row into states
    trans_action: np.ndarray  # (k,) int64
    trans_dst: np.ndarray  # (k,) int64 row into states
    trans_prob: np.ndarray  # (k,) float64 joint P(not terminal, dst)
    _index: dict[bytes, int] | None = field(default=None, repr=False, compare=False)

    @property
    def num_states(self) -> int:
        return int(self.states.shape[0])

    @property
    def num_actions(self) -> int:
        return int(self.known.shape[1])

    @property
    def dim(self) -> int:
        return int(self.states.shape[1])

    def index_of(self, state: Any) -> int | None:
        """Row of ``state`` in ``states``, or None if the model never saw it."""
        if self._index is None:
            # Built on first use: a snapshot that is only forwarded never pays for it.
            self._index = {state_key(row): i for i, row in enumerate(self.states)}
        return self._index.get(state_key(state))

    def to_dict(self) -> dict[str, np.ndarray | int]:
        d: dict[str, np.ndarray | int] = {name: getattr(self, name) for name in _ARRAYS}
        # Explicit sizes so an empty model still says how many actions and features it has
        # after a codec that might not keep zero-length shapes.
        d["num_actions"] = self.num_actions
        d["dim"] = self.dim
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TabularModel:
        """Build from :meth:`to_dict` output, checking everything; ValueError on bad data."""
        if not isinstance(d, dict):
            raise ValueError(f"tabular model must be a dict, got {type(d).__name__}")
        expected = set(_ARRAYS) | {"num_actions", "dim"}
        missing = expected - set(d)
        extra = set(d) - expected
        if missing:
            raise ValueError(f"tabular model is missing keys: {sorted(missing)}")
        if extra:
            raise ValueError(f"tabular model has unexpected keys: {sorted(extra)}")
        num_actions, dim = d["num_actions"], d["dim"]
        for name, v in (("num_actions", num_actions), ("dim", dim)):
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        num_actions, dim = int(num_actions), int(dim)

        arrays: dict[str, Any] = {}  # the checked arrays, by field name
        for name, (dtype, ndim) in _ARRAYS.items():
            a = d[name]
            if not isinstance(a, np.ndarray):
                raise ValueError(f"{name} must be a numpy array, got {type(a).__name__}")
            if a.dtype != np.dtype(dtype):
                raise ValueError(f"{name} has dtype {a.dtype}, expected {np.dtype(dtype)}")
            if a.size == 0 and a.ndim != ndim:
                # An empty array may lose its shape in transit; restore the canonical one.
                a = a.reshape((0, dim if name == "states" else num_actions) if ndim == 2
                              else (0,))
            if a.ndim != ndim:
                raise ValueError(f"{name} has {a.ndim} dimensions, expected {ndim}")
            arrays[name] = a

        states = arrays["states"]
        n = states.shape[0]
        if states.shape[1] != dim:
            raise ValueError(f"states has {states.shape[1]} features, dim says {dim}")
        for name in ("known", "reward", "terminal"):
            if arrays[name].shape != (n, num_actions):
                raise ValueError(
                    f"{name} has shape {arrays[name].shape}, expected ({n}, {num_actions})"
                )
        k = arrays["trans_src"].shape[0]
        for name in ("trans_action", "trans_dst", "trans_prob"):
            if arrays[name].shape[0] != k:
                raise ValueError(f"{name} has {arrays[name].shape[0]} entries, trans_src has {k}")
        if not np.all(np.isfinite(states)):
            raise ValueError("states contains NaN or infinity")
        if n and np.unique(states + 0.0, axis=0).shape[0] != n:
            raise ValueError("states contains duplicate rows")

        known, reward, terminal = arrays["known"], arrays["reward"], arrays["terminal"]
        if not np.all(np.isfinite(reward)):
            raise ValueError("reward contains NaN or infinity")
        if not np.all((terminal >= 0.0) & (terminal <= 1.0)):
            raise ValueError("terminal probabilities must lie in [0, 1]")

        src, act, dst, prob = (arrays[x] for x in ("trans_src", "trans_action", "trans_dst",
                                                   "trans_prob"))
        if k:
            if src.min() < 0 or src.max() >= n:
                raise ValueError(f"trans_src out of range [0, {n})")
            if dst.min() < 0 or dst.max() >= n:
                raise ValueError(f"trans_dst out of range [0, {n})")
            if act.min() < 0 or act.max() >= num_actions:
                raise ValueError(f"trans_action out of range [0, {num_actions})")
            if not np.all((prob >= 0.0) & (prob <= 1.0)):
                raise ValueError("trans_prob must lie in [0, 1]")
            if not np.all(known[src, act]):
                raise ValueError("successors are listed for a pair that is not known")
            triple = (src * num_actions + act) * max(n, 1) + dst
            if np.unique(triple).shape[0] != k:
                raise ValueError("a (src, action, dst) successor is listed twice")
        mass = np.bincount(src * num_actions + act, weights=prob,
                           minlength=n * num_actions).reshape(n, num_actions)
        total = mass + terminal
        bad = known & (np.abs(total - 1.0) > PROB_TOL)
        if np.any(bad):
            r, a = np.argwhere(bad)[0]
            raise ValueError(
                f"known pair (state {r}, action {a}): terminal + successor probabilities sum "
                f"to {total[r, a]:.9g}, not 1"
            )
        return cls(**arrays)

    @classmethod
    def empty(cls, dim: int, num_actions: int) -> TabularModel:
        return cls(
            states=np.zeros((0, dim)),
            known=np.zeros((0, num_actions), dtype=bool),
            reward=np.zeros((0, num_actions)),
            terminal=np.zeros((0, num_actions)),
            trans_src=np.zeros(0, dtype=np.int64),
            trans_action=np.zeros(0, dtype=np.int64),
            trans_dst=np.zeros(0, dtype=np.int64),
            trans_prob=np.zeros(0),
        )
