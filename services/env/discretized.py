"""Any env seen through bins: each continuous feature becomes its bin index 0..n-1.

The agent then learns and plans on a small discrete MDP (the reference's
``DiscretizationAgent``, used whenever it is given ``--nstates`` with a tree model): coarser
than the true state, but every bin's effects are learned from all visits to it, which on
Mountain Car learns far faster than modelling the real-valued state. Rewards, termination
and the env's own dynamics are untouched; ``info["true_state"]`` keeps the real state.
Discrete features pass through unchanged.

    --env-opt bins=10        (every continuous feature in 10 bins)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.env.base import Environment
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition


def bin_indices(x: np.ndarray, low: np.ndarray, high: np.ndarray, counts: np.ndarray
                ) -> np.ndarray:
    """Each value's equal-width bin index 0..count-1 over [low, high], where its count is
    positive; values whose count is 0 pass through unchanged."""
    binned = counts > 0
    width = (high - low) / np.maximum(counts, 1)
    idx = np.floor((x - low) / np.where(binned & (width > 0), width, 1.0))
    idx = np.clip(idx, 0, np.maximum(counts - 1, 0))
    return np.where(binned, idx, x)


class Discretized(Environment):
    """``inner`` with its continuous features replaced by bin indices."""

    def __init__(self, inner: Environment, bins: int | list[int]) -> None:
        spec = inner.spec
        counts = [int(bins)] * spec.dim if isinstance(bins, int) else [int(b) for b in bins]
        if len(counts) != spec.dim:
            raise ValueError(f"bins: {len(counts)} counts for {spec.dim} features")
        if any(b < 1 for b in counts):
            raise ValueError(f"bins must be >= 1, got {counts}")
        self.inner = inner
        # Discrete features get a count of 0: they pass through.
        self._counts = np.array([0 if f.discrete else n
                                 for f, n in zip(spec.features, counts, strict=True)])
        self._lows, self._highs = spec.lows, spec.highs
        features = tuple(
            FeatureSpec(name=f.name, min=0, max=n - 1, discrete=True) if not f.discrete else f
            for f, n in zip(spec.features, counts, strict=True)
        )
        self._spec = spec.model_copy(update={"features": features})

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    @property
    def hints_enabled(self) -> bool:  # type: ignore[override]
        return self.inner.hints_enabled

    @hints_enabled.setter
    def hints_enabled(self, value: bool) -> None:
        self.inner.hints_enabled = value

    def bin_of(self, state: Any) -> np.ndarray:
        """The state as the agent sees it: continuous features as bin indices."""
        return bin_indices(np.asarray(state, dtype=np.float64), self._lows, self._highs,
                           self._counts)

    def _info(self, state: np.ndarray, info: dict[str, Any]) -> dict[str, Any]:
        return {"true_state": state, **info}

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        s, info = self.inner.reset(seed)
        return self.bin_of(s), self._info(s, info)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        s, r, terminated, truncated, info = self.inner.step(action)
        return self.bin_of(s), r, terminated, truncated, self._info(s, info)

    def set_state(self, state: Any) -> None:
        """Put the inner env in a real (undiscretized) ``state``."""
        self.inner.set_state(state)  # type: ignore[attr-defined]

    def seed_experiences(self) -> list[Transition]:
        return [Transition(self.bin_of(t.s), t.a, t.r, self.bin_of(t.s2), t.terminal)
                for t in self.inner.seed_experiences()]

    def __getattr__(self, name: str) -> Any:
        # Whatever else the inner env offers (landmarks, hidden state) stays reachable.
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)
