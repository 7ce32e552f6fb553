"""What an environment is: actions, features and rewards. Plain data, no bus."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from shared.reward_expr import compile_expression
from shared.structure import ActionStructure, ObjectView, check_structure


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


class FeatureSpec(BaseModel):
    """One state feature: its range and whether it takes only integer values."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = Field(min_length=1, max_length=64)
    min: float
    max: float
    discrete: bool = True
    # A continuous feature's resolution for a planner's table of states: how many equal
    # bins its range splits into (None: the planner's default). An env that knows the
    # scale its dynamics act on says so here, rather than every user finding it out.
    bins: int | None = Field(default=None, ge=1, le=1_000_000)

    @field_validator("min", "max")
    @classmethod
    def _finite_bound(cls, v: float) -> float:
        return _finite("feature bound", v)

    @model_validator(mode="after")
    def _ordered(self) -> FeatureSpec:
        if self.min > self.max:
            raise ValueError(f"feature {self.name!r}: min {self.min} > max {self.max}")
        return self

    @property
    def range(self) -> float:
        return self.max - self.min


class RewardModel(BaseModel):
    """An env's reward and termination as known functions of a transition, written in the
    expression language of :mod:`shared.reward_expr` over ``x`` (state), ``a`` (action
    index) and ``y`` (next state), e.g. reward ``where(y[0] >= 0.6, 0, -1)``, terminal
    ``y[0] >= 0.6``. ``terminal`` is a condition (or a probability in [0, 1])."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    reward: str = Field(min_length=1, max_length=4000)
    terminal: str = Field(default="0", min_length=1, max_length=4000)

    @model_validator(mode="after")
    def _parses(self) -> RewardModel:
        self.check(None)
        return self

    def check(self, dim: int | None) -> None:
        """ValueError naming the field unless both expressions parse (and, with ``dim``,
        index only features 0..dim-1)."""
        for field in ("reward", "terminal"):
            try:
                compile_expression(getattr(self, field), dim)
            except ValueError as exc:
                raise ValueError(f"reward_model.{field}: {exc}") from None

    def evaluate(self, x: Any, a: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """(reward (M,), probability of ending (M,) in [0, 1]) of M transitions: ``x`` and
        ``y`` (M, D) states, ``a`` (M,) action indices."""
        reward = compile_expression(self.reward)(x, a, y)
        terminal = np.clip(compile_expression(self.terminal)(x, a, y), 0.0, 1.0)
        return reward, terminal


class EnvSpec(BaseModel):
    """The contract every agent plans against (the gymnasium 'spaces' of rtmba)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = Field(min_length=1, max_length=128)
    num_actions: int = Field(ge=1, le=1024)
    action_names: tuple[str, ...] = ()
    features: tuple[FeatureSpec, ...] = Field(min_length=1, max_length=4096)
    reward_min: float
    reward_max: float
    stochastic: bool = True
    episodic: bool = True
    # The reward is real-valued (a function of continuous quantities, e.g. -10 |v - v*|)
    # rather than a few distinct values: model learners then regress it instead of
    # classifying every distinct value seen.
    reward_continuous: bool = False
    # Optional knowledge of the dynamics, for the learners that use it (shared/structure.py):
    # per action, the parents of each next feature, the reward and termination (a DBN)...
    structure: tuple[ActionStructure, ...] | None = None
    # ... and the state seen as objects with relations between them.
    objects: ObjectView | None = None
    # ... and the reward and termination as known expressions of a transition.
    reward_model: RewardModel | None = None

    @field_validator("reward_min", "reward_max")
    @classmethod
    def _finite_reward(cls, v: float) -> float:
        return _finite("reward bound", v)

    @model_validator(mode="after")
    def _consistent(self) -> EnvSpec:
        if self.reward_min > self.reward_max:
            raise ValueError(f"reward_min {self.reward_min} > reward_max {self.reward_max}")
        if self.action_names and len(self.action_names) != self.num_actions:
            raise ValueError(
                f"action_names has {len(self.action_names)} names for {self.num_actions} actions"
            )
        names = [f.name for f in self.features]
        if len(set(names)) != len(names):
            raise ValueError(f"feature names repeat: {names}")
        if self.structure is not None:
            check_structure(self.structure, self.num_actions, self.dim)
        if self.objects is not None:
            self.objects.check(self.dim)
        if self.reward_model is not None:
            self.reward_model.check(self.dim)
        return self

    @property
    def dim(self) -> int:
        return len(self.features)

    @property
    def lows(self) -> np.ndarray:
        return np.array([f.min for f in self.features], dtype=np.float64)

    @property
    def highs(self) -> np.ndarray:
        return np.array([f.max for f in self.features], dtype=np.float64)

    @property
    def reward_range(self) -> float:
        return self.reward_max - self.reward_min

    def qmax(self, gamma: float) -> float:
        return self.reward_max / (1.0 - gamma)

    def state_problem(self, state: Any) -> str | None:
        """Why ``state`` does not fit this spec, or None when it does."""
        values = np.asarray(state, dtype=np.float64)
        if values.shape != (self.dim,):
            return f"state has shape {values.shape}, expected ({self.dim},)"
        if not np.all(np.isfinite(values)):
            return "state contains NaN or infinity"
        for i, (f, x) in enumerate(zip(self.features, values, strict=True)):
            if x < f.min - 1e-9 or x > f.max + 1e-9:
                return f"feature {i} ({f.name}) = {x} is outside [{f.min}, {f.max}]"
        return None
