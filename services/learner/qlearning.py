"""Q-learning (Watkins): tabular on discrete or binned states, or linear over tile codes.

Plain object, no bus. The reference's ``qlearner`` defaults: epsilon-greedy 0.1, alpha 0.3,
gamma 0.99, Q starts at 0 (with -1 step rewards, untried actions look best, so the agent
explores systematically early on).

Update per transition: ``Q(s,a) += alpha (r + gamma max_a' Q(s2,a') - Q(s,a))``; the
bootstrap term is dropped only for a true terminal. A step-cap truncation arrives with
``terminal=False`` and bootstraps from ``s2`` as any other step.

Model-free: there is no model for a planner. A learner service publishes action values
straight to the actor: :meth:`touched_states` are the states whose values changed since the
last call, :meth:`q_values` their rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from services.learner.tile_coding import Binner, TileCoder
from shared.choice import explore
from shared.description import EnvSpec
from shared.options import keyword_arguments, option
from shared.transition import Transition

_INITIAL_ROWS = 256


class TabularQ:
    """Q rows keyed by binned state, created on first update; unseen states read ``q0``.

    Each row also keeps the last raw state that fell in it, so rows can be reported as
    states the actor will look up (for discrete specs the raw state is the key).
    """

    def __init__(self, spec: EnvSpec, nstates: int | Sequence[int] | None, q0: float = 0.0
                 ) -> None:
        self.spec = spec
        self.binner = Binner(spec, nstates)
        self.num_actions = spec.num_actions
        self.q0 = float(q0)
        self._index: dict[bytes, int] = {}
        self._n = 0
        self._q = np.full((_INITIAL_ROWS, self.num_actions), self.q0)
        self._keys = np.zeros((_INITIAL_ROWS, spec.dim))
        self._raw = np.zeros((_INITIAL_ROWS, spec.dim))

    @property
    def num_rows(self) -> int:
        return self._n

    def find(self, state: np.ndarray) -> int | None:
        return self._index.get(self.binner.key(state).tobytes())

    def row(self, state: np.ndarray) -> int:
        """The row of ``state``, created (at q0) if new; remembers ``state`` as its raw."""
        key = self.binner.key(state)
        kb = key.tobytes()
        i = self._index.get(kb)
        if i is None:
            if self._n == self._q.shape[0]:
                self._grow()
            i = self._n
            self._index[kb] = i
            self._keys[i] = key
            self._n += 1
        self._raw[i] = state
        return i

    def _grow(self) -> None:
        cap = 2 * self._q.shape[0]
        q = np.full((cap, self.num_actions), self.q0)
        q[: self._n] = self._q[: self._n]
        self._q = q
        for name in ("_keys", "_raw"):
            old = getattr(self, name)
            new = np.zeros((cap, self.spec.dim))
            new[: self._n] = old[: self._n]
            setattr(self, name, new)

    @property
    def q(self) -> np.ndarray:
        """All rows (a view: row i of states()); write through ``set``."""
        return self._q[: self._n]

    def raw_states(self, rows: np.ndarray | None = None) -> np.ndarray:
        return self._raw[: self._n].copy() if rows is None else self._raw[rows].copy()

    def values(self, states: np.ndarray) -> np.ndarray:
        x = np.asarray(states, dtype=np.float64).reshape(-1, self.spec.dim)
        out = np.full((x.shape[0], self.num_actions), self.q0)
        for j, key in enumerate(self.binner.key(x)):
            i = self._index.get(key.tobytes())
            if i is not None:
                out[j] = self._q[i]
        return out

    def max_value(self, state: np.ndarray) -> float:
        i = self.find(state)
        return float(self._q[i].max()) if i is not None else self.q0

    def state_dict(self) -> dict[str, Any]:
        n = self._n
        return {"keys": self._keys[:n].copy(), "raw": self._raw[:n].copy(),
                "q": self._q[:n].copy()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        dim, na = self.spec.dim, self.num_actions
        keys = np.asarray(d["keys"], dtype=np.float64).reshape(-1, dim)
        n = keys.shape[0]
        raw = np.asarray(d["raw"], dtype=np.float64).reshape(n, dim)
        q = np.asarray(d["q"], dtype=np.float64).reshape(n, na)
        if not np.all(np.isfinite(q)):
            raise ValueError("checkpoint Q values are not finite")
        index = {(k + 0.0).tobytes(): i for i, k in enumerate(keys)}
        if len(index) != n:
            raise ValueError("checkpoint keys repeat")
        if not np.array_equal(self.binner.key(raw).reshape(n, dim), keys + 0.0):
            raise ValueError("checkpoint raw states do not fall in their keys' rows")
        cap = max(_INITIAL_ROWS, n)
        self._q = np.full((cap, na), self.q0)
        self._keys = np.zeros((cap, dim))
        self._raw = np.zeros((cap, dim))
        self._q[:n], self._keys[:n], self._raw[:n] = q, keys, raw
        self._index, self._n = index, n


class TileQ:
    """Linear action values over tile codes: ``Q(s, a) = sum of w[tile, a]`` over the active
    tiles. ``update`` divides the step size by the number of tilings, so ``alpha`` means
    the same as in a table (one update moves Q(s,a) by alpha times the error)."""

    def __init__(self, spec: EnvSpec, tilings: int, tiles: int | Sequence[int] = 10,
                 hash_size: int | None = None, q0: float = 0.0) -> None:
        self.spec = spec
        self.coder = TileCoder(spec, tilings=tilings, tiles=tiles, hash_size=hash_size)
        self.num_actions = spec.num_actions
        self.w = np.full((self.coder.num_features, self.num_actions),
                         float(q0) / self.coder.tilings)

    def values(self, states: np.ndarray) -> np.ndarray:
        idx = self.coder.active(np.asarray(states, dtype=np.float64).reshape(-1, self.spec.dim))
        return self.w[idx].sum(axis=1)

    def value_row(self, active: np.ndarray) -> np.ndarray:
        return self.w[active].sum(axis=0)

    def state_dict(self) -> dict[str, Any]:
        return {"w": self.w.copy()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        w = np.asarray(d["w"], dtype=np.float64)
        if w.shape != self.w.shape:
            raise ValueError(f"checkpoint weights have shape {w.shape}, expected {self.w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("checkpoint weights are not finite")
        self.w = w.copy()


def _check_transition(t: Transition, num_actions: int) -> tuple[int, float]:
    a = int(t.a)
    if a != t.a or not 0 <= a < num_actions:
        raise ValueError(f"action must be an integer in 0..{num_actions - 1}, got {t.a!r}")
    r = float(t.r)
    if not np.isfinite(r):
        raise ValueError(f"reward must be finite, got {t.r!r}")
    return a, r


class _Touched:
    """Raw states whose values changed since the last ``take`` (deduplicated, in order)."""

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self._states: dict[bytes, np.ndarray] = {}

    def add(self, state: np.ndarray) -> None:
        s = np.asarray(state, dtype=np.float64) + 0.0
        self._states[s.tobytes()] = s

    def take(self) -> np.ndarray:
        out = np.array(list(self._states.values())).reshape(-1, self.dim)
        self._states = {}
        return out


@dataclass(frozen=True)
class QLearningOptions:
    """Q-learning (learner.options)."""

    alpha: float = option(0.3, "step size (divided over the tilings with tile coding)",
                          gt=0, le=1)
    gamma: float = option(0.99, "discount of the learning target", ge=0, lt=1)
    epsilon: float = option(0.1, "epsilon-greedy's chance of a uniform action", ge=0, le=1)
    nstates: int | tuple[int, ...] | None = option(
        None, "bins per continuous feature for a table (none: tile coding there)", ge=1)
    tilings: int | None = option(None, "tile coding with this many tilings (none: a table, "
                                       "or 10 tilings with continuous features)", ge=1)
    tiles: int | tuple[int, ...] = option(10, "tiles per continuous feature and tiling", ge=1)
    hash_size: int | None = option(None, "hash the tiles into this many weights (none: all)",
                                   ge=1)
    q0: float = option(0.0, "initial action value")
    exploration: Literal["greedy", "epsilon", "boltzmann"] = option(
        "epsilon", "the policy its own act() follows (the actor's exploration on the bus)")
    tau: float = option(0.2, "Boltzmann temperature", gt=0)


class QLearningAgent:
    """Q-learning over a table (discrete or ``nstates``-binned features) or tile codes.

    ``tilings``: None for a table; an int for linear Q over that many tilings with
    ``tiles`` tiles per continuous feature. With continuous features and neither
    ``nstates`` nor ``tilings`` given, it tile-codes with 10 tilings x 10 tiles
    (docs/algorithms.md). ``exploration`` / ``epsilon`` / ``tau`` are what :meth:`act` uses;
    a learner service leaves acting to the actor, which should use the same settings.
    """

    name = "qlearning"
    is_model_free = True
    publishes_policy = True  # no planner: its Q rows go straight to the actor
    Options: ClassVar[type] = QLearningOptions

    @classmethod
    def from_options(cls, spec: EnvSpec, options: Any, seed: int | None = 0) -> Any:
        """Built from its options class (the registry's way)."""
        return cls(spec, seed=seed, **keyword_arguments(options))

    def __init__(self, spec: EnvSpec, alpha: float = 0.3, gamma: float = 0.99,
                 epsilon: float = 0.1, nstates: int | Sequence[int] | None = None,
                 tilings: int | None = None, tiles: int | Sequence[int] = 10,
                 hash_size: int | None = None, q0: float = 0.0, exploration: str = "epsilon",
                 tau: float = 0.2, seed: int | None = 0) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        self.spec = spec
        self.alpha, self.gamma = float(alpha), float(gamma)
        self.epsilon, self.exploration, self.tau = float(epsilon), exploration, float(tau)
        self.rng = np.random.default_rng(seed)
        continuous = any(not f.discrete for f in spec.features)
        if tilings is None and nstates is None and continuous:
            tilings = 10
        self.table: TabularQ | None = None
        self.tiles: TileQ | None = None
        if tilings is None:
            self.table = TabularQ(spec, nstates, q0)
        else:
            self.tiles = TileQ(spec, tilings, tiles, hash_size, q0)
        self._touched = _Touched(spec.dim)
        self.updates = 0

    # -- values ------------------------------------------------------------------------

    def q_values(self, states: np.ndarray) -> np.ndarray:
        """Action values of each row of ``states``: (n, A)."""
        if self.table is not None:
            return self.table.values(states)
        assert self.tiles is not None
        return self.tiles.values(states)

    def q_row(self, state: np.ndarray) -> np.ndarray:
        return self.q_values(np.asarray(state, dtype=np.float64)[None, :])[0]

    def act(self, state: np.ndarray) -> int:
        return explore(self.q_row(state), self.rng, self.exploration, self.epsilon, self.tau)

    def touched_states(self) -> np.ndarray:
        """States updated since the last call, (k, dim). Exact for a table over discrete
        features; with bins or tiles an update also moves neighbouring states' values, so
        a publisher should send the actor's current state's row too."""
        return self._touched.take()

    # -- learning ----------------------------------------------------------------------

    def update(self, t: Transition) -> float:
        """One Q-learning update; returns the TD error."""
        a, r = _check_transition(t, self.spec.num_actions)
        s = np.asarray(t.s, dtype=np.float64)
        if self.table is not None:
            boot = 0.0 if t.terminal else self.table.max_value(t.s2)
            i = self.table.row(s)
            delta = r + self.gamma * boot - self.table.q[i, a]
            self.table.q[i, a] += self.alpha * delta
        else:
            assert self.tiles is not None
            boot = 0.0 if t.terminal else float(self.q_row(t.s2).max())
            active = self.tiles.coder.active(s)
            delta = r + self.gamma * boot - float(self.tiles.w[active, a].sum())
            np.add.at(self.tiles.w[:, a], active, self.alpha / self.tiles.coder.tilings * delta)
        self._touched.add(s)
        self.updates += 1
        return delta

    def absorb(self, batch: list[Transition]) -> bool:
        """Learn each transition in order; True when any action value changed."""
        changed = False
        for t in batch:
            changed |= self.update(t) != 0.0
        return changed

    def snapshot(self) -> dict[str, Any]:
        """Every stored state's action values, ``{"kind": "q", "states", "q"}``.

        A table lists all its rows (a whole policy, e.g. for a ``full`` policy message
        after a restart). Tile coding has no finite list of states: the snapshot is empty,
        and rows are computed on demand with :meth:`q_values`.
        """
        if self.table is not None:
            states = self.table.raw_states()
            return {"kind": "q", "states": states, "q": self.table.values(states)}
        return {"kind": "q", "states": np.zeros((0, self.spec.dim)),
                "q": np.zeros((0, self.spec.num_actions))}

    # -- checkpoints -------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        body = self.table.state_dict() if self.table is not None else \
            self.tiles.state_dict()  # type: ignore[union-attr]
        return {"agent": self.name, "representation": "table" if self.table else "tiles",
                "dim": self.spec.dim, "num_actions": self.spec.num_actions,
                "updates": self.updates, **body}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; ValueError (agent unchanged) on bad data."""
        rep = "table" if self.table is not None else "tiles"
        if d.get("agent") != self.name or d.get("representation") != rep:
            raise ValueError(f"checkpoint is for {d.get('agent')!r}/{d.get('representation')!r},"
                             f" this agent is {self.name!r}/{rep!r}")
        if int(d["dim"]) != self.spec.dim or int(d["num_actions"]) != self.spec.num_actions:
            raise ValueError("checkpoint dim or number of actions differs from the spec")
        if self.table is not None:
            self.table.load_state_dict(d)
        else:
            assert self.tiles is not None
            self.tiles.load_state_dict(d)
        self.updates = int(d["updates"])


def policy_rows(agent: Any, current: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows a learner service publishes for a policy-publishing agent: the states it
    touched since the last call plus ``current`` (the actor's state(s), one or many rows;
    always included, since with bins or tiles an update moves states it did not touch),
    deduplicated, with their action values. Returns (states (k, dim), q (k, A))."""
    dim = agent.spec.dim
    parts = [agent.touched_states().reshape(-1, dim)]
    if current is not None:
        parts.append(np.asarray(current, dtype=np.float64).reshape(-1, dim))
    states = np.concatenate(parts) + 0.0
    if states.shape[0] > 1:
        states = np.unique(states, axis=0)
    return states, agent.q_values(states)
