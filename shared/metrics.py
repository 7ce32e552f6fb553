"""Counters and a mergeable latency histogram, written as JSON a person can read."""

from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

# Log-spaced bins from 1 microsecond to 100 s: constant memory, percentiles within ~2%.
_EDGES_MS = np.logspace(-3, 5, 801)


class Histogram:
    """Latency histogram in milliseconds (values <= 0 count in the first bin)."""

    def __init__(self) -> None:
        self.counts = np.zeros(len(_EDGES_MS) + 1, dtype=np.int64)
        self.max = 0.0
        self.n = 0

    def add(self, value_ms: float) -> None:
        self.counts[int(np.searchsorted(_EDGES_MS, value_ms))] += 1
        self.n += 1
        if value_ms > self.max:
            self.max = value_ms

    def percentile(self, p: float) -> float:
        if self.n == 0:
            return 0.0
        target = math.ceil(self.n * p / 100.0)
        idx = int(np.searchsorted(np.cumsum(self.counts), target))
        if idx == 0:
            return 0.0
        return float(min(_EDGES_MS[min(idx, len(_EDGES_MS) - 1)], self.max))

    def summary(self) -> dict[str, float]:
        return {
            "p50": round(self.percentile(50), 4),
            "p99": round(self.percentile(99), 4),
            "max": round(self.max, 4),
            "n": self.n,
        }

    def state(self) -> dict[str, Any]:
        nz = np.nonzero(self.counts)[0]
        return {"bins": nz.tolist(), "counts": self.counts[nz].tolist(), "max": self.max}

    def load(self, state: dict[str, Any]) -> None:
        self.counts[:] = 0
        self.counts[np.asarray(state.get("bins", []), dtype=np.int64)] = state.get("counts", [])
        self.n = int(self.counts.sum())
        self.max = float(state.get("max", 0.0))


class Metrics:
    """A service's figures. Thread-safe counters; ``snapshot()`` gives nested dicts."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counters: dict[str, float] = {}
        self.gauges: dict[str, Any] = {}
        self.histograms: dict[str, Histogram] = {}

    def inc(self, name: str, by: float = 1) -> None:
        with self._lock:
            self.counters[name] = self.counters.get(name, 0) + by

    def set(self, name: str, value: Any) -> None:
        with self._lock:
            self.gauges[name] = value

    def get(self, name: str, default: float = 0) -> float:
        with self._lock:
            return self.counters.get(name, default)

    def observe(self, name: str, value_ms: float) -> None:
        with self._lock:
            hist = self.histograms.get(name)
            if hist is None:
                hist = self.histograms[name] = Histogram()
            hist.add(value_ms)

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            flat: dict[str, Any] = dict(self.counters)
            flat.update(self.gauges)
            for name, hist in self.histograms.items():
                flat[name] = hist.summary()
        return nest(flat)

    def state(self) -> dict[str, Any]:
        """Everything needed to continue counting after a restart."""
        with self._lock:
            return {
                "counters": dict(self.counters),
                "histograms": {k: h.state() for k, h in self.histograms.items()},
            }

    def restore(self, state: dict[str, Any]) -> None:
        with self._lock:
            self.counters.update(state.get("counters", {}))
            for name, hstate in state.get("histograms", {}).items():
                hist = self.histograms.setdefault(name, Histogram())
                hist.load(hstate)


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{'a.b': 1} -> {'a': {'b': 1}}; a dotted name never overwrites a nested group."""
    out: dict[str, Any] = {}
    for key in sorted(flat):
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = node[part] = {} if child is None else {"value": child}
            node = child
        if isinstance(node.get(parts[-1]), dict):
            node[parts[-1]]["value"] = flat[key]
        else:
            node[parts[-1]] = flat[key]
    return out


def write_json_atomic(path: Path, data: Any) -> None:
    """Write so a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_default))
    os.replace(tmp, path)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def metrics_file_name(service: str, service_id: str) -> str:
    """``metrics/<name>.json`` in the run dir: ``actor.json`` for the first (default-id)
    instance of a service, ``actor-actor1.json`` for the others of a fleet."""
    return f"{service}.json" if service_id == f"{service}0" else f"{service}-{service_id}.json"
