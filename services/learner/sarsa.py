"""SARSA(lambda) with tile coding and replacing traces (GP-RMAX's baseline).

Plain object, no bus. Linear action values over tile codes (:class:`TileQ`); discrete
features pass through the tile coder, so on an all-discrete spec this is tabular
SARSA(lambda).

**Pairing.** SARSA's target needs the next action: the update for (s, a, r, s2) waits for
the next experience (s2, a', ...) of the same episode. ``absorb`` therefore expects the
actor's experiences **in order, from one actor** (the order the actor produced them).
Each experience is held as *pending* until its successor arrives:

- the successor continues the episode (its ``s`` equals the pending ``s2``): target
  ``r + gamma Q(s2, a')`` with ``a'`` the successor's action;
- a terminal experience closes the episode at once: target ``r``;
- a truncated end (step cap) is not terminal. Either the caller says so with
  :meth:`end_episode`, or the next experience starts elsewhere (its ``s`` differs from the
  pending ``s2``, i.e. the env was reset). Then the pending experience bootstraps from the
  expected value of ``s2`` under the epsilon-greedy policy, since no ``a'`` was taken.

Either end clears the traces. (If a reset happens to land exactly on the pending ``s2``
and nobody called :meth:`end_episode`, the two episodes are treated as one: the only
effect is that traces run on for a few more steps.)

Replacing traces: on visiting (s, a) the traces of s's active tiles for action a are set
to 1 (not incremented); all traces decay by gamma * lambda per step and are dropped below
``trace_cutoff``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from services.learner.qlearning import TileQ, _check_transition, _Touched
from shared.choice import boltzmann_probs, explore
from shared.description import EnvSpec
from shared.options import keyword_arguments, option
from shared.transition import Transition


@dataclass(frozen=True)
class SarsaOptions:
    """SARSA(lambda) with tile coding (learner.options)."""

    alpha: float = option(0.3, "step size, divided over the tilings", gt=0, le=1)
    gamma: float = option(0.99, "discount", ge=0, lt=1)
    lam: float = option(0.9, "trace decay lambda", ge=0, le=1)
    epsilon: float = option(0.1, "epsilon-greedy's chance of a uniform action", ge=0, le=1)
    tilings: int = option(10, "tilings of the tile coder", ge=1)
    tiles: int | tuple[int, ...] = option(10, "tiles per continuous feature and tiling", ge=1)
    hash_size: int | None = option(None, "hash the tiles into this many weights (none: all)",
                                   ge=1)
    q0: float = option(0.0, "initial action value")
    trace_cutoff: float = option(0.01, "traces below this are dropped", ge=0, lt=1)
    exploration: Literal["greedy", "epsilon", "boltzmann"] = option(
        "epsilon", "the policy its target's expectation follows (the actor's on the bus)")
    tau: float = option(0.2, "Boltzmann temperature", gt=0)


class SarsaLambdaAgent:
    """SARSA(lambda), linear over tiles, replacing traces; see the module docstring.

    Defaults: alpha 0.3 (per update, divided over the tilings), gamma 0.99, lambda 0.9,
    epsilon-greedy 0.1, 10 tilings x 10 tiles per continuous feature, Q from 0.
    """

    name = "sarsa"
    is_model_free = True
    publishes_policy = True  # no planner: its Q rows go straight to the actor
    Options: ClassVar[type] = SarsaOptions

    @classmethod
    def from_options(cls, spec: EnvSpec, options: Any, seed: int | None = 0) -> Any:
        """Built from its options class (the registry's way)."""
        return cls(spec, seed=seed, **keyword_arguments(options))

    def __init__(self, spec: EnvSpec, alpha: float = 0.3, gamma: float = 0.99,
                 lam: float = 0.9, epsilon: float = 0.1, tilings: int = 10,
                 tiles: int | Sequence[int] = 10, hash_size: int | None = None,
                 q0: float = 0.0, trace_cutoff: float = 0.01, exploration: str = "epsilon",
                 tau: float = 0.2, seed: int | None = 0) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if not 0.0 <= gamma < 1.0 or not 0.0 <= lam <= 1.0:
            raise ValueError(f"gamma must be in [0, 1) and lambda in [0, 1], got {gamma}, {lam}")
        self.spec = spec
        self.alpha, self.gamma, self.lam = float(alpha), float(gamma), float(lam)
        self.epsilon, self.exploration, self.tau = float(epsilon), exploration, float(tau)
        self.trace_cutoff = float(trace_cutoff)
        self.rng = np.random.default_rng(seed)
        self.tiles = TileQ(spec, tilings, tiles, hash_size, q0)
        self._na = spec.num_actions
        self._step = self.alpha / self.tiles.coder.tilings
        # Sparse traces over flat (tile * A + action) indices.
        self._trace_idx = np.zeros(0, dtype=np.int64)
        self._trace_val = np.zeros(0)
        # Raw states under the current traces, with the trace value they were set to
        # (decayed alongside), so touched_states can name what an update moved.
        self._trace_states: dict[bytes, list[Any]] = {}
        self._pending: Transition | None = None
        self._touched = _Touched(spec.dim)
        self.updates = 0

    # -- values ------------------------------------------------------------------------

    def q_values(self, states: np.ndarray) -> np.ndarray:
        return self.tiles.values(states)

    def q_row(self, state: np.ndarray) -> np.ndarray:
        return self.q_values(np.asarray(state, dtype=np.float64)[None, :])[0]

    def act(self, state: np.ndarray) -> int:
        return explore(self.q_row(state), self.rng, self.exploration, self.epsilon, self.tau)

    def touched_states(self) -> np.ndarray:
        """States whose traces were updated since the last call (their values moved)."""
        return self._touched.take()

    def _expected_value(self, q_row: np.ndarray) -> float:
        # The epsilon-greedy policy's expectation (greedy ties share the greedy mass).
        if self.exploration == "boltzmann":
            return float(boltzmann_probs(q_row, self.tau) @ q_row)
        eps = self.epsilon if self.exploration == "epsilon" else 0.0
        return float((1.0 - eps) * q_row.max() + eps * q_row.mean())

    # -- learning ----------------------------------------------------------------------

    def _learn(self, t: Transition, boot: float) -> float:
        """One SARSA(lambda) update of (t.s, t.a) towards ``t.r + gamma * boot``."""
        a, r = _check_transition(t, self._na)
        s = np.asarray(t.s, dtype=np.float64)
        active = self.tiles.coder.active(s)
        delta = r + self.gamma * boot - float(self.tiles.w[active, a].sum())
        # Replacing traces: (active tiles, a) become exactly 1.
        flat = np.unique(active * self._na + a)
        keep = ~np.isin(self._trace_idx, flat)
        self._trace_idx = np.concatenate([self._trace_idx[keep], flat])
        self._trace_val = np.concatenate([self._trace_val[keep], np.ones(flat.size)])
        key = (s + 0.0).tobytes()
        self._trace_states[key] = [s, 1.0]
        wflat = self.tiles.w.reshape(-1)  # a view: writes go into w
        wflat[self._trace_idx] += self._step * delta * self._trace_val
        for st, _ in self._trace_states.values():
            self._touched.add(st)
        # Decay, then drop what no longer matters.
        decay = self.gamma * self.lam
        self._trace_val *= decay
        live = self._trace_val >= self.trace_cutoff
        self._trace_idx, self._trace_val = self._trace_idx[live], self._trace_val[live]
        for k in list(self._trace_states):
            entry = self._trace_states[k]
            entry[1] *= decay
            if entry[1] < self.trace_cutoff:
                del self._trace_states[k]
        self.updates += 1
        return delta

    def _clear_traces(self) -> None:
        self._trace_idx = np.zeros(0, dtype=np.int64)
        self._trace_val = np.zeros(0)
        self._trace_states = {}

    def end_episode(self) -> bool:
        """The episode ended without a terminal (a step cap): close the pending experience
        with an expected bootstrap and clear the traces. True if anything was learned."""
        p, self._pending = self._pending, None
        if p is None:
            return False
        self._learn(p, self._expected_value(self.q_row(p.s2)))
        self._clear_traces()
        return True

    def absorb(self, batch: list[Transition]) -> bool:
        """Learn from consecutive experiences (see the module docstring); True when any
        action value changed."""
        changed = False
        for t in batch:
            _check_transition(t, self._na)
            p = self._pending
            if p is not None:
                if np.array_equal(np.asarray(t.s, dtype=np.float64),
                                  np.asarray(p.s2, dtype=np.float64)):
                    s2 = np.asarray(p.s2, dtype=np.float64)
                    self._learn(p, float(self.q_row(s2)[int(t.a)]))
                    self._pending = None
                    changed = True
                else:
                    changed |= self.end_episode()  # the env was reset in between
            if t.terminal:
                self._learn(t, 0.0)
                self._clear_traces()
                changed = True
            else:
                self._pending = t
        return changed

    def snapshot(self) -> dict[str, Any]:
        """No finite state list under tile coding: rows are computed with q_values."""
        return {"kind": "q", "states": np.zeros((0, self.spec.dim)),
                "q": np.zeros((0, self._na))}

    # -- checkpoints -------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Weights and the in-flight episode (traces, pending experience)."""
        p = self._pending
        return {
            "agent": self.name, "dim": self.spec.dim, "num_actions": self._na,
            "updates": self.updates, **self.tiles.state_dict(),
            "trace_idx": self._trace_idx.copy(), "trace_val": self._trace_val.copy(),
            "pending": None if p is None else {
                "s": np.asarray(p.s, dtype=np.float64), "a": int(p.a), "r": float(p.r),
                "s2": np.asarray(p.s2, dtype=np.float64), "terminal": bool(p.terminal)},
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        if d.get("agent") != self.name:
            raise ValueError(f"checkpoint is for {d.get('agent')!r}, not {self.name!r}")
        if int(d["dim"]) != self.spec.dim or int(d["num_actions"]) != self._na:
            raise ValueError("checkpoint dim or number of actions differs from the spec")
        idx = np.asarray(d["trace_idx"], dtype=np.int64).ravel()
        val = np.asarray(d["trace_val"], dtype=np.float64).ravel()
        if idx.shape != val.shape or (idx.size and (idx.min() < 0
                                                    or idx.max() >= self.tiles.w.size)):
            raise ValueError("checkpoint traces are malformed")
        self.tiles.load_state_dict(d)
        self._trace_idx, self._trace_val = idx.copy(), val.copy()
        self._trace_states = {}
        p = d.get("pending")
        self._pending = None if p is None else Transition(
            np.asarray(p["s"], dtype=np.float64), int(p["a"]), float(p["r"]),
            np.asarray(p["s2"], dtype=np.float64), bool(p["terminal"]))
        self.updates = int(d["updates"])
