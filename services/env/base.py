"""The environment contract, gymnasium-style, that every built-in or user env implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from shared.description import EnvSpec
from shared.transition import Transition


class Environment(ABC):
    """A task an agent acts in. ``terminated`` is a true end of the task; the per-episode
    step cap (``truncated``) is applied by the env service, not here."""

    @property
    @abstractmethod
    def spec(self) -> EnvSpec:
        """Actions, feature ranges, reward range, stochastic, episodic."""

    @abstractmethod
    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` re-seeds the env's random generator."""

    @abstractmethod
    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action``: (next state, reward, terminated, truncated, info)."""

    # ``--env-opt hints=false`` turns a built-in env's seed experiences off.
    hints_enabled: bool = True

    def seed_experiences(self) -> list[Transition]:
        """Transitions given to the learner before the first action (a human's hints)."""
        return []

    def hints(self) -> list[Transition]:
        """The seed experiences to give the learner: none when they are turned off."""
        return self.seed_experiences() if self.hints_enabled else []
