"""The environment contract, gymnasium-style, that every built-in or user env implements,
and the bookkeeping the built-in envs share on top of it."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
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


class BuiltinEnv(Environment):
    """The bookkeeping every built-in env shares: its spec, a generator seeded at
    construction and re-seeded by ``reset(seed=...)``, and an episode that ``reset`` or
    ``set_state`` starts and a terminal step ends, with each action and placed state
    checked against the spec."""

    def __init__(self, spec: EnvSpec, seed: int | None) -> None:
        self._spec = spec
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._started = False
        self._done = False
        self._steps = 0

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def _reseed(self, seed: int | None) -> None:
        """``reset``'s rule: a seed starts the generator afresh, None carries it on."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def _hint_rng(self) -> np.random.Generator:
        """A generator of its own from the construction seed, so hints drawn from it are
        reproducible and leave the episodes' generator alone."""
        return np.random.default_rng(self._seed)

    def _begin_episode(self) -> None:
        self._started = True
        self._done = False
        self._steps = 0

    def _time_up(self, cap: int) -> bool:
        """Count a step; True once ``cap`` steps (0: no cap) have been taken in this
        episode: an env's own time limit, reported as ``truncated``, not ``terminated``."""
        self._steps += 1
        return 0 < cap <= self._steps

    @property
    def _step_name(self) -> str:
        """How step()'s errors name the env."""
        return type(self).__name__

    def _checked_action(self, action: int) -> int:
        """``action`` as an int, once the episode is running and the action in range."""
        if not self._started:
            raise RuntimeError(f"{self._step_name}.step() called before reset()")
        if self._done:
            raise RuntimeError(f"{self._step_name}.step() called after the episode "
                               "terminated; call reset()")
        n = self._spec.num_actions
        a = int(action)
        if a != action or not 0 <= a < n:
            allowed = "0 or 1" if n == 2 else f"an integer in 0..{n - 1}"
            raise ValueError(f"action must be {allowed}, got {action!r}")
        return a

    def _checked_state(self, state: Any, *, integer: bool = False,
                       problem_of: Callable[[np.ndarray], str | None] | None = None
                       ) -> np.ndarray:
        """``state`` as float64 values, or a ValueError saying why the env cannot be put
        there: outside the spec, not integers (with ``integer``), or ``problem_of``'s
        env-specific reason."""
        values = np.asarray(state, dtype=np.float64)
        problem = self._spec.state_problem(values)
        if problem is None and integer and not np.all(values == np.round(values)):
            problem = "features must be integers"
        if problem is None and problem_of is not None:
            problem = problem_of(values)
        if problem is not None:
            raise ValueError(f"invalid {self._spec.name} state {values.tolist()}: {problem}")
        return values
