"""A planner's view of a sharded learner: the parts it publishes, combined.

Shard i of S publishes snapshots of its outputs' forests (``ModelSnapshot.shard``,
``shards``, ``outputs``). Parts are consistent when they have learned the same data: the
same ``learned`` count and per-actor ``experience_seqs``. :class:`ModelParts` keeps each
shard's recent parts and, as parts arrive, hands on the newest consistent full set (every
shard's part of the same data) as one snapshot, once it is newer than the last one handed
on. A shard that fell behind and learned two batches in one update published no part of
the data between them; the others' parts of the data it did publish are still kept, so
the set is found. Parts of different data are never mixed. A snapshot of an unsharded
learner passes through unchanged.

The combined snapshot's ``version`` is the sum of its parts' versions (it grows with each
newer part and is the same in every planner), its progress fields (``experience_seqs``,
``obs_seqs``, ``learned``) those of the set, so a budgeted plan waits for the data every
part has learned. It carries no model body when its parts' bodies are those last handed on
(a shard only reported progress).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from shared.forest.combine import combine_parts
from shared.messages import ModelSnapshot

KEEP = 16  # parts kept per shard while the others catch up

DataKey = tuple[int, tuple[tuple[str, int], ...]]


def data_key(snap: ModelSnapshot) -> DataKey:
    """What a part has learned: parts with equal keys learned the same experiences."""
    return snap.learned, tuple(sorted(snap.experience_seqs.items()))


@dataclass
class _Part:
    snap: ModelSnapshot  # with its model body (a progress report borrows the last body)
    arrived: float  # monotonic


class ModelParts:
    """Each shard's recent parts; :meth:`offer` returns what the planner should take."""

    def __init__(self, observe: Callable[[str, float], Any] | None = None,
                 combine: Callable[[list[tuple[dict[str, Any], list[int]]]], dict[str, Any]]
                 = combine_parts) -> None:
        self._observe = observe or (lambda _name, _value: None)
        self._combine = combine
        self._lock = threading.Lock()
        self._shards = 0
        self._run_agent: tuple[str, str] | None = None
        self._parts: dict[int, dict[DataKey, _Part]] = {}
        self._last: DataKey | None = None  # the set last handed on
        self._last_versions: tuple[int, ...] = ()
        self.refused: list[str] = []  # why parts were dropped (newest last, a few kept)

    def offer(self, snap: ModelSnapshot) -> ModelSnapshot | None:
        """``snap`` itself for an unsharded learner; for a part, the newest consistent set
        combined when it is newer than the last one, else None."""
        if snap.shards <= 1:
            if snap.model is not None:
                self._observe("model_ready_ms", (time.time() - snap.t) * 1e3)
            return snap
        with self._lock:
            if not self._keep(snap):
                return None
            return self._newest_set()

    def _refuse(self, why: str) -> bool:
        self.refused = [*self.refused[-9:], why]
        return False

    def _keep(self, snap: ModelSnapshot) -> bool:
        if self._run_agent is None:
            self._shards, self._run_agent = snap.shards, (snap.run, snap.agent)
        if (snap.run, snap.agent) != self._run_agent or snap.shards != self._shards:
            return self._refuse(f"part {snap.shard}/{snap.shards} of {snap.agent} where the "
                                f"parts are of {self._shards} shards of {self._run_agent[1]}")
        parts = self._parts.setdefault(snap.shard, {})
        key = data_key(snap)
        if self._last is not None and key[0] <= self._last[0]:
            return False  # data the planner already holds a model of
        if snap.model is None:
            # Progress: the shard's body of that version covers these data too.
            body = next((p.snap for p in parts.values() if p.snap.version == snap.version),
                        None)
            if body is None:
                return False
            snap = snap.model_copy(update={"model": body.model})
        parts.setdefault(key, _Part(snap, time.monotonic()))
        while len(parts) > KEEP:
            del parts[min(parts)]
        return True

    def _newest_set(self) -> ModelSnapshot | None:
        if len(self._parts) < self._shards:
            return None
        common = set.intersection(*(set(p) for p in self._parts.values()))
        newer = [k for k in common if self._last is None or k[0] > self._last[0]]
        if not newer:
            return None
        key = max(newer)
        chosen = [self._parts[i][key] for i in range(self._shards)]
        for parts in self._parts.values():  # older data is of no more use
            for old in [k for k in parts if k[0] < key[0]]:
                del parts[old]
        versions = tuple(p.snap.version for p in chosen)
        snaps = [p.snap for p in chosen]
        model = None
        if versions != self._last_versions:
            started = time.perf_counter()
            try:
                model = self._combine([(s.model or {}, list(s.outputs)) for s in snaps])
            except ValueError as exc:
                self._refuse(f"parts of data {key[0]} do not combine: {exc}")
                return None
            self._observe("combine_ms", (time.perf_counter() - started) * 1e3)
            self._observe("model_ready_ms", (time.time() - min(s.t for s in snaps)) * 1e3)
            self._observe("parts_wait_ms", (time.monotonic() - min(p.arrived for p in chosen))
                          * 1e3)
        self._last, self._last_versions = key, versions
        newest = max(snaps, key=lambda s: s.t)
        return ModelSnapshot(
            run=newest.run, learner_id=snaps[0].learner_id, agent=newest.agent,
            version=sum(versions), experience_seq=max(s.experience_seq for s in snaps),
            learned=key[0], obs_seq=min(s.obs_seq for s in snaps),
            experience_seqs=dict(key[1]), obs_seqs=_lowest(s.obs_seqs for s in snaps),
            model=model, t=newest.t,
        )


def _lowest(maps: Any) -> dict[str, int]:
    """Per id, the lowest of the maps' sequence numbers (what every part has learned)."""
    out: dict[str, int] = {}
    for m in maps:
        for k, v in m.items():
            out[k] = min(out.get(k, v), v)
    return out
