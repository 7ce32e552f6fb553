"""Dyna-Q (Sutton 1990): tabular Q-learning plus k simulated updates from a learned
tabular model after every real step.

Plain object, no bus. Per real transition: one Q-learning update, the model records the
outcome, then ``k`` (default 1000) simulated Q-learning updates, each on a previously
observed (s, a) drawn uniformly, with an outcome (s2, r, terminal) drawn from that pair's
empirical distribution.

The model keeps, per observed pair, a uniform reservoir sample of at most ``reservoir``
outcomes (exactly all of them until the pair has been tried that often), so memory is
bounded per pair. The k simulated updates are sequential, each reading the values the
previous one wrote (as in Sutton's Dyna-Q); the loop is jitted (numba) and draws its
random numbers from the agent's own generator beforehand, so runs are reproducible.

Continuous features are binned (``nstates`` per feature, default 10), as the model is a
table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from services.learner.qlearning import TabularQ, _check_transition
from shared.choice import explore
from shared.description import EnvSpec
from shared.kernels import kernel
from shared.options import keyword_arguments, option
from shared.transition import Transition

_INITIAL_PAIRS = 256


@kernel
def _simulate(q: np.ndarray, pair_row: np.ndarray, pair_act: np.ndarray, pair_n: np.ndarray,
              out_s2: np.ndarray, out_r: np.ndarray, out_term: np.ndarray, num_pairs: int,
              u_pair: np.ndarray, u_out: np.ndarray, alpha: float, gamma: float,
              touched: np.ndarray) -> None:
    """len(u_pair) sequential Q-learning updates on sampled (pair, outcome)."""
    reservoir = out_s2.shape[1]
    na = q.shape[1]
    for i in range(u_pair.shape[0]):
        p = min(int(u_pair[i] * num_pairs), num_pairs - 1)
        filled = min(pair_n[p], reservoir)
        j = min(int(u_out[i] * filled), filled - 1)
        row, a = pair_row[p], pair_act[p]
        target = out_r[p, j]
        if not out_term[p, j]:
            s2 = out_s2[p, j]
            best = q[s2, 0]
            for b in range(1, na):
                best = max(best, q[s2, b])
            target += gamma * best
        q[row, a] += alpha * (target - q[row, a])
        touched[row] = True


@dataclass(frozen=True)
class DynaOptions:
    """Dyna-Q (learner.options)."""

    alpha: float = option(0.3, "step size", gt=0, le=1)
    gamma: float = option(0.99, "discount", ge=0, lt=1)
    epsilon: float = option(0.1, "epsilon-greedy's chance of a uniform action", ge=0, le=1)
    k: int = option(1000, "simulated updates from the learned model per real step", ge=0)
    nstates: int | tuple[int, ...] | None = option(
        None, "bins per continuous feature (none: 10 where a feature is continuous)", ge=1)
    reservoir: int = option(32, "next states kept per state-action", ge=1)
    q0: float = option(0.0, "initial action value")
    exploration: Literal["greedy", "epsilon", "boltzmann"] = option(
        "epsilon", "the policy its own act() follows (the actor's exploration on the bus)")
    tau: float = option(0.2, "Boltzmann temperature", gt=0)


class DynaAgent:
    """Dyna-Q over a table; see the module docstring. Defaults as Q-learning's (alpha 0.3,
    gamma 0.99, epsilon-greedy 0.1, Q from 0) plus ``k = 1000`` simulated updates."""

    name = "dyna"
    is_model_free = False  # it learns a model ...
    publishes_policy = True  # ... but plans inside absorb: its Q goes straight to the actor
    # The model's pair slots, (re)allocated together by _alloc: each pair's row, action and
    # outcome count, and its reservoir of sampled outcomes.
    _pair_row: np.ndarray
    _pair_act: np.ndarray
    _pair_n: np.ndarray
    _out_s2: np.ndarray
    _out_r: np.ndarray
    _out_term: np.ndarray
    Options: ClassVar[type] = DynaOptions

    @classmethod
    def from_options(cls, spec: EnvSpec, options: Any, seed: int | None = 0) -> Any:
        """Built from its options class (the registry's way)."""
        return cls(spec, seed=seed, **keyword_arguments(options))

    def __init__(self, spec: EnvSpec, alpha: float = 0.3, gamma: float = 0.99,
                 epsilon: float = 0.1, k: int = 1000, nstates: int | Sequence[int] | None = None,
                 reservoir: int = 32, q0: float = 0.0,
                 exploration: str = "epsilon", tau: float = 0.2, seed: int | None = 0) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if k < 0 or reservoir < 1:
            raise ValueError(f"need k >= 0 and reservoir >= 1; got {k}, {reservoir}")
        self.spec = spec
        self.alpha, self.gamma, self.k = float(alpha), float(gamma), int(k)
        self.epsilon, self.exploration, self.tau = float(epsilon), exploration, float(tau)
        self.reservoir = int(reservoir)
        self.rng = np.random.default_rng(seed)
        if nstates is None and any(not f.discrete for f in spec.features):
            nstates = 10
        self.table = TabularQ(spec, nstates, q0)
        self._na = spec.num_actions
        self._slot: dict[int, int] = {}  # row * A + action -> pair slot
        self._p = 0
        self._alloc(_INITIAL_PAIRS)
        self._touched_rows: set[int] = set()
        self.updates = 0
        self.simulated = 0

    def _alloc(self, cap: int) -> None:
        old = getattr(self, "_pair_row", None)
        r = self.reservoir
        arrays = {
            "_pair_row": np.zeros(cap, dtype=np.int64),
            "_pair_act": np.zeros(cap, dtype=np.int64),
            "_pair_n": np.zeros(cap, dtype=np.int64),
            "_out_s2": np.zeros((cap, r), dtype=np.int64),
            "_out_r": np.zeros((cap, r)),
            "_out_term": np.zeros((cap, r), dtype=bool),
        }
        if old is not None:
            for name, new in arrays.items():
                new[: self._p] = getattr(self, name)[: self._p]
        for name, new in arrays.items():
            setattr(self, name, new)

    # -- values ------------------------------------------------------------------------

    def q_values(self, states: np.ndarray) -> np.ndarray:
        return self.table.values(states)

    def q_row(self, state: np.ndarray) -> np.ndarray:
        return self.q_values(np.asarray(state, dtype=np.float64)[None, :])[0]

    def act(self, state: np.ndarray) -> int:
        return explore(self.q_row(state), self.rng, self.exploration, self.epsilon, self.tau)

    def touched_states(self) -> np.ndarray:
        """Raw states of the rows changed (really or in simulation) since the last call."""
        rows = np.fromiter(sorted(self._touched_rows), dtype=np.int64)
        self._touched_rows = set()
        return self.table.raw_states(rows)

    @property
    def num_pairs(self) -> int:
        return self._p

    # -- model -------------------------------------------------------------------------

    def _record(self, row: int, a: int, s2_row: int, r: float, terminal: bool) -> None:
        pid = row * self._na + a
        p = self._slot.get(pid)
        if p is None:
            if self._p == self._pair_row.shape[0]:
                self._alloc(2 * self._p)
            p = self._p
            self._slot[pid] = p
            self._pair_row[p], self._pair_act[p] = row, a
            self._p += 1
        n = int(self._pair_n[p])
        j = n if n < self.reservoir else int(self.rng.integers(n + 1))
        if j < self.reservoir:  # reservoir sampling keeps a uniform sample of all outcomes
            self._out_s2[p, j], self._out_r[p, j], self._out_term[p, j] = s2_row, r, terminal
        self._pair_n[p] = n + 1

    def _plan(self) -> None:
        if self.k == 0 or self._p == 0:
            return
        q = self.table.q
        touched = np.zeros(q.shape[0], dtype=np.bool_)
        _simulate(q, self._pair_row, self._pair_act, self._pair_n, self._out_s2, self._out_r,
                  self._out_term, self._p, self.rng.random(self.k), self.rng.random(self.k),
                  self.alpha, self.gamma, touched)
        self._touched_rows.update(np.flatnonzero(touched).tolist())
        self.simulated += self.k

    # -- learning ----------------------------------------------------------------------

    def update(self, t: Transition) -> float:
        """One real step: Q-learning update, model update, k simulated updates."""
        a, r = _check_transition(t, self._na)
        s = np.asarray(t.s, dtype=np.float64)
        s2_row = self.table.row(np.asarray(t.s2, dtype=np.float64))
        row = self.table.row(s)
        q = self.table.q
        boot = 0.0 if t.terminal else float(q[s2_row].max())
        delta = r + self.gamma * boot - q[row, a]
        q[row, a] += self.alpha * delta
        self._touched_rows.add(row)
        self._record(row, a, s2_row, r, bool(t.terminal))
        self._plan()
        self.updates += 1
        return float(delta)

    def absorb(self, batch: list[Transition]) -> bool:
        """Learn each transition in order (each followed by k simulated updates)."""
        for t in batch:
            self.update(t)
        return bool(batch)

    def snapshot(self) -> dict[str, Any]:
        """Every row's action values, ``{"kind": "q", "states", "q"}`` (a whole policy)."""
        states = self.table.raw_states()
        return {"kind": "q", "states": states, "q": self.table.values(states)}

    # -- checkpoints -------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        n = self._p
        return {
            "agent": self.name, "dim": self.spec.dim, "num_actions": self._na,
            "reservoir": self.reservoir, "updates": self.updates, "simulated": self.simulated,
            **self.table.state_dict(),
            "pair_row": self._pair_row[:n].copy(), "pair_act": self._pair_act[:n].copy(),
            "pair_n": self._pair_n[:n].copy(), "out_s2": self._out_s2[:n].copy(),
            "out_r": self._out_r[:n].copy(), "out_term": self._out_term[:n].copy(),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; ValueError (agent unchanged) on bad data."""
        if d.get("agent") != self.name:
            raise ValueError(f"checkpoint is for {d.get('agent')!r}, not {self.name!r}")
        if int(d["dim"]) != self.spec.dim or int(d["num_actions"]) != self._na \
                or int(d["reservoir"]) != self.reservoir:
            raise ValueError("checkpoint dim, actions or reservoir size differs")
        row = np.asarray(d["pair_row"], dtype=np.int64).ravel()
        n = row.size
        act = np.asarray(d["pair_act"], dtype=np.int64).reshape(n)
        cnt = np.asarray(d["pair_n"], dtype=np.int64).reshape(n)
        s2 = np.asarray(d["out_s2"], dtype=np.int64).reshape(n, self.reservoir)
        rew = np.asarray(d["out_r"], dtype=np.float64).reshape(n, self.reservoir)
        term = np.asarray(d["out_term"], dtype=bool).reshape(n, self.reservoir)
        rows = np.asarray(d["keys"]).reshape(-1, self.spec.dim).shape[0]
        if n and (row.min() < 0 or row.max() >= rows or act.min() < 0 or act.max() >= self._na
                  or cnt.min() < 1 or s2.min() < 0 or s2.max() >= rows):
            raise ValueError("checkpoint model entries out of range")
        if np.unique(row * self._na + act).size != n:
            raise ValueError("checkpoint pairs repeat")
        self.table.load_state_dict(d)
        self._p = 0
        self._alloc(max(_INITIAL_PAIRS, n))
        self._pair_row[:n], self._pair_act[:n], self._pair_n[:n] = row, act, cnt
        self._out_s2[:n], self._out_r[:n], self._out_term[:n] = s2, rew, term
        self._p = n
        self._slot = {int(r) * self._na + int(a): i for i, (r, a) in enumerate(zip(row, act,
                                                                                   strict=True))}
        self._touched_rows = set()
        self.updates, self.simulated = int(d["updates"]), int(d["simulated"])
