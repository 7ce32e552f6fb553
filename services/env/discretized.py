"""Any env seen through bins: each continuous feature becomes its bin index 0..n-1.

The agent then learns and plans on a small discrete MDP (the reference's
``DiscretizationAgent``, used whenever it is given ``--nstates`` with a tree model): coarser
than the true state, but every bin's effects are learned from all visits to it, which on
Mountain Car learns far faster than modelling the real-valued state. Rewards, termination
and the env's own dynamics are untouched; ``info["true_state"]`` keeps the real state.
Discrete features pass through unchanged.

    --env-opt bins=10                  (every continuous feature in 10 bins)
    --env-opt bins=10 bin_align=zero   (bins of the same width, one centred on 0)

``bin_align=zero`` is the reference's scheme: each value is rounded to the nearest multiple
of the width (range / N), so a range around 0 gets N + 1 bins and 0 is a bin's centre.
On Mountain Car that matters: a car at rest in the valley stays in one velocity bin, where
edge-aligned bins split it at 0, so tiny velocity sign flips move it between two bins whose
plans disagree, and the agent alternates pushes that cancel.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.env.base import Environment
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

BIN_ALIGNS = ("edges", "zero")


def zero_aligned_offsets(low: np.ndarray, high: np.ndarray, counts: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """For ``bin_align=zero``: each feature's lowest multiple index and its number of bins."""
    width = (high - low) / np.maximum(counts, 1)
    safe = np.where(width > 0, width, 1.0)
    first = _round_half_away(low / safe)
    last = _round_half_away(high / safe)
    return first, (last - first + 1).astype(int)


def _round_half_away(v: np.ndarray) -> np.ndarray:
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def zero_aligned_indices(x: np.ndarray, low: np.ndarray, high: np.ndarray,
                         counts: np.ndarray) -> np.ndarray:
    """Each value's bin among the multiples of width = range / count (one centred on 0),
    numbered from 0 at ``low``'s bin; values whose count is 0 pass through unchanged."""
    binned = counts > 0
    width = (high - low) / np.maximum(counts, 1)
    safe = np.where(binned & (width > 0), width, 1.0)
    first, n_bins = zero_aligned_offsets(low, high, counts)
    idx = np.clip(_round_half_away(x / safe) - first, 0, np.maximum(n_bins - 1, 0))
    return np.where(binned, idx, x)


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

    def __init__(self, inner: Environment, bins: int | list[int], align: str = "edges"
                 ) -> None:
        if align not in BIN_ALIGNS:
            raise ValueError(f"bin_align must be one of {', '.join(BIN_ALIGNS)}, got {align!r}")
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
        self.align = align
        n_bins = (zero_aligned_offsets(self._lows, self._highs, self._counts)[1]
                  if align == "zero" else self._counts)
        features = tuple(
            FeatureSpec(name=f.name, min=0, max=int(n) - 1, discrete=True)
            if not f.discrete else f
            for f, n in zip(spec.features, n_bins, strict=True)
        )
        # The known reward is written over the continuous values, not the bin indices.
        self._spec = spec.model_copy(update={"features": features, "reward_model": None})

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    @property
    def hints_enabled(self) -> bool:
        return self.inner.hints_enabled

    @hints_enabled.setter
    def hints_enabled(self, value: bool) -> None:
        self.inner.hints_enabled = value

    def bin_of(self, state: Any) -> np.ndarray:
        """The state as the agent sees it: continuous features as bin indices."""
        binning = zero_aligned_indices if self.align == "zero" else bin_indices
        return binning(np.asarray(state, dtype=np.float64), self._lows, self._highs,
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
