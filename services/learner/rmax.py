"""Flat R-Max model (Brafman & Tennenholtz): counts per (state, action), known after m visits.

Plain object, no bus: ``add`` transitions, ``snapshot`` the model for a value iteration
planner (:mod:`services.planner.value_iteration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from shared.description import EnvSpec
from shared.options import option
from shared.snapshots.tabular import TabularModel, state_key
from shared.transition import Transition

_INITIAL_STATES = 64
_INITIAL_TRANS = 256


class RMaxModel:
    """Tabular R-Max model over absolute transitions.

    Statistics are **frozen once a pair is known**: only a pair's first ``known_count``
    visits are counted; later visits of a known pair are ignored (they still count in
    ``num_experiences``). This is classic R-Max; it means the snapshot changes only when a
    pair becomes known (at most states x actions times), which keeps re-planning cheap.

    A known pair's reward is the mean of its m rewards, its ``terminal`` the fraction of them
    that ended the task, and each successor's probability its count / m (terminal visits
    contribute to ``terminal`` only, never to successors). A step-cap truncation must come in
    with ``terminal=False``; it is then an ordinary transition.

    ``add`` is O(1) amortised (growable arrays, dicts keyed by state bytes); ``snapshot``
    copies arrays, O(states x actions + known successors).

    States are numbered in the order they are first seen and never renumbered, so a
    planner can keep action values across snapshots by row.
    """

    def __init__(self, spec: EnvSpec, known_count: int = 5) -> None:
        if known_count < 1:
            raise ValueError(f"known_count must be >= 1, got {known_count}")
        self.spec = spec
        self.known_count = int(known_count)
        self._dim = spec.dim
        self._na = spec.num_actions
        self._reset()

    def _reset(self) -> None:
        d, na = self._dim, self._na
        self._index: dict[bytes, int] = {}
        self._n = 0
        self._states = np.zeros((_INITIAL_STATES, d))
        self._count = np.zeros((_INITIAL_STATES, na), dtype=np.int64)
        self._rsum = np.zeros((_INITIAL_STATES, na))
        self._tcount = np.zeros((_INITIAL_STATES, na), dtype=np.int64)
        self._known = np.zeros((_INITIAL_STATES, na), dtype=bool)
        # Successor counts of pairs still being counted: pair id (s * A + a) -> {dst: count}.
        self._pending: dict[int, dict[int, int]] = {}
        # Successors of known pairs, appended when a pair becomes known (frozen after).
        self._k = 0
        self._tsrc = np.zeros(_INITIAL_TRANS, dtype=np.int64)
        self._tact = np.zeros(_INITIAL_TRANS, dtype=np.int64)
        self._tdst = np.zeros(_INITIAL_TRANS, dtype=np.int64)
        self._tcnt = np.zeros(_INITIAL_TRANS, dtype=np.int64)
        self._num_experiences = 0
        self._num_known = 0

    # -- sizes -------------------------------------------------------------------------

    @property
    def num_experiences(self) -> int:
        """Transitions given to :meth:`add` (including ignored visits of known pairs)."""
        return self._num_experiences

    @property
    def num_states(self) -> int:
        return self._n

    @property
    def num_known(self) -> int:
        return self._num_known

    # -- learning ----------------------------------------------------------------------

    def _intern(self, state: Any) -> int:
        key = state_key(state)
        i = self._index.get(key)
        if i is not None:
            return i
        values = np.frombuffer(key, dtype=np.float64)
        if values.shape[0] != self._dim:
            raise ValueError(f"state has {values.shape[0]} features, expected {self._dim}")
        if not np.all(np.isfinite(values)):
            raise ValueError("state contains NaN or infinity")
        if self._n == self._states.shape[0]:
            self._grow_states()
        i = self._n
        self._states[i] = values
        self._index[key] = i
        self._n += 1
        return i

    def _grow_states(self) -> None:
        cap = 2 * self._states.shape[0]

        def grow(a: np.ndarray) -> np.ndarray:
            out = np.zeros((cap,) + a.shape[1:], dtype=a.dtype)
            out[: a.shape[0]] = a
            return out

        self._states = grow(self._states)
        self._count = grow(self._count)
        self._rsum = grow(self._rsum)
        self._tcount = grow(self._tcount)
        self._known = grow(self._known)

    def _append_trans(self, src: int, action: int, dst: int, count: int) -> None:
        if self._k == self._tsrc.shape[0]:
            cap = 2 * self._k
            for name in ("_tsrc", "_tact", "_tdst", "_tcnt"):
                old = getattr(self, name)
                new = np.zeros(cap, dtype=np.int64)
                new[: self._k] = old
                setattr(self, name, new)
        k = self._k
        self._tsrc[k], self._tact[k], self._tdst[k], self._tcnt[k] = src, action, dst, count
        self._k += 1

    def add(self, t: Transition) -> bool:
        """Learn one transition; True when the snapshot changed (a pair just became known)."""
        a = int(t.a)
        if a != t.a or not 0 <= a < self._na:
            raise ValueError(f"action must be an integer in 0..{self._na - 1}, got {t.a!r}")
        r = float(t.r)
        if not np.isfinite(r):
            raise ValueError(f"reward must be finite, got {t.r!r}")
        s = self._intern(t.s)
        self._num_experiences += 1
        if self._known[s, a]:
            return False  # frozen: see the class docstring
        self._count[s, a] += 1
        self._rsum[s, a] += r
        pid = s * self._na + a
        if t.terminal:
            self._tcount[s, a] += 1
        else:
            dst = self._intern(t.s2)
            succ = self._pending.setdefault(pid, {})
            succ[dst] = succ.get(dst, 0) + 1
        if self._count[s, a] < self.known_count:
            return False
        self._make_known(s, a)
        return True

    def _make_known(self, s: int, a: int) -> None:
        self._known[s, a] = True
        self._num_known += 1
        for dst, c in sorted(self._pending.pop(s * self._na + a, {}).items()):
            self._append_trans(s, a, dst, c)

    # -- output ------------------------------------------------------------------------

    def snapshot(self) -> TabularModel:
        """The current model (copies; later ``add`` calls do not change it)."""
        n, k, m = self._n, self._k, float(self.known_count)
        known = self._known[:n].copy()
        return TabularModel(
            states=self._states[:n].copy(),
            known=known,
            reward=np.where(known, self._rsum[:n] / m, 0.0),
            terminal=np.where(known, self._tcount[:n] / m, 0.0),
            trans_src=self._tsrc[:k].copy(),
            trans_action=self._tact[:k].copy(),
            trans_dst=self._tdst[:k].copy(),
            trans_prob=self._tcnt[:k] / m,
        )

    # -- checkpoints -------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume, as plain ints and numpy arrays."""
        n, k = self._n, self._k
        ps, pa, pd, pc = [], [], [], []
        for pid, succ in self._pending.items():
            for dst, c in succ.items():
                ps.append(pid // self._na)
                pa.append(pid % self._na)
                pd.append(dst)
                pc.append(c)
        return {
            "known_count": self.known_count,
            "dim": self._dim,
            "num_actions": self._na,
            "num_experiences": self._num_experiences,
            "states": self._states[:n].copy(),
            "count": self._count[:n].copy(),
            "reward_sum": self._rsum[:n].copy(),
            "terminal_count": self._tcount[:n].copy(),
            # Successor counts of known and of still-counting pairs, in one list.
            "succ_src": np.concatenate([self._tsrc[:k], np.array(ps, dtype=np.int64)]),
            "succ_action": np.concatenate([self._tact[:k], np.array(pa, dtype=np.int64)]),
            "succ_dst": np.concatenate([self._tdst[:k], np.array(pd, dtype=np.int64)]),
            "succ_count": np.concatenate([self._tcnt[:k], np.array(pc, dtype=np.int64)]),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`; ValueError (model unchanged) on bad data."""
        keys = {"known_count", "dim", "num_actions", "num_experiences", "states", "count",
                "reward_sum", "terminal_count", "succ_src", "succ_action", "succ_dst",
                "succ_count"}
        if set(d) != keys:
            raise ValueError(f"rmax checkpoint keys differ: missing {sorted(keys - set(d))}, "
                             f"unexpected {sorted(set(d) - keys)}")
        if int(d["known_count"]) != self.known_count:
            raise ValueError(f"checkpoint has known_count {d['known_count']}, "
                             f"this model {self.known_count}")
        if int(d["dim"]) != self._dim or int(d["num_actions"]) != self._na:
            raise ValueError(f"checkpoint is for dim {d['dim']} and {d['num_actions']} actions, "
                             f"this model has {self._dim} and {self._na}")
        states = np.asarray(d["states"], dtype=np.float64).reshape(-1, self._dim)
        n = states.shape[0]
        count = np.asarray(d["count"], dtype=np.int64).reshape(n, self._na)
        rsum = np.asarray(d["reward_sum"], dtype=np.float64).reshape(n, self._na)
        tcount = np.asarray(d["terminal_count"], dtype=np.int64).reshape(n, self._na)
        succ = [np.asarray(d[x], dtype=np.int64).ravel()
                for x in ("succ_src", "succ_action", "succ_dst", "succ_count")]
        src, act, dst, cnt = succ
        if len({x.shape[0] for x in succ}) != 1:
            raise ValueError("succ_* arrays differ in length")
        if np.any((count < 0) | (count > self.known_count)) or np.any(tcount > count) \
                or np.any(tcount < 0):
            raise ValueError("counts out of range")
        if src.size and (src.min() < 0 or src.max() >= n or dst.min() < 0 or dst.max() >= n
                         or act.min() < 0 or act.max() >= self._na or cnt.min() < 1):
            raise ValueError("successor entries out of range")
        per_pair = np.bincount(src * self._na + act, weights=cnt, minlength=n * self._na)
        if not np.array_equal(per_pair.reshape(n, self._na) + tcount, count):
            raise ValueError("successor and terminal counts do not add up to visit counts")
        if np.unique(states + 0.0, axis=0).shape[0] != n:
            raise ValueError("checkpoint states repeat")

        self._reset()
        for row in states:
            self._intern(row)
        self._count[:n] = count
        self._rsum[:n] = rsum
        self._tcount[:n] = tcount
        self._num_experiences = int(d["num_experiences"])
        known = count >= self.known_count
        for s, a, ds, c in zip(src.tolist(), act.tolist(), dst.tolist(), cnt.tolist(),
                               strict=True):
            pend = self._pending.setdefault(s * self._na + a, {})
            pend[ds] = pend.get(ds, 0) + c
        for s, a in np.argwhere(known).tolist():
            self._make_known(s, a)


@dataclass(frozen=True)
class RMaxOptions:
    """R-Max's counts (learner.options)."""

    known_count: int = option(5, "a state-action is known after this many visits (m)",
                              ge=1, le=10_000)


class RMaxAgent:
    """R-Max behind the learner service's interface: its model goes to value iteration."""

    name = "rmax"
    model_kind: ClassVar[str] = "tabular"
    Options: ClassVar[type] = RMaxOptions

    def __init__(self, spec: EnvSpec, options: RMaxOptions, seed: int = 0) -> None:
        self.model = RMaxModel(spec, known_count=options.known_count)

    def absorb(self, batch: list[Transition]) -> bool:
        changed = False
        for t in batch:
            changed |= self.model.add(t)
        return changed

    def snapshot(self) -> dict[str, Any]:
        return self.model.snapshot().to_dict()
