"""The learners a learner service can run, behind one small interface."""

from __future__ import annotations

from typing import Any, Protocol

from shared.config import LearnerConfig
from shared.description import EnvSpec
from shared.transition import Transition


class LearnerAgent(Protocol):
    name: str

    def absorb(self, batch: list[Transition]) -> bool:
        """Learn from a batch; True when the published model must change."""

    def snapshot(self) -> dict[str, Any]:
        """The model as plain arrays, in the format its planner reads."""


def publishes_policy(agent: Any) -> bool:
    """Model-free agents (and Dyna, which plans inside the learner) give the actor their
    action values directly: ``q_values(states)`` and ``touched_states()``."""
    return bool(getattr(agent, "is_model_free", False) or getattr(agent, "publishes_policy",
                                                                  False))


class RMaxAgent:
    name = "rmax"

    def __init__(self, spec: EnvSpec, cfg: LearnerConfig) -> None:
        from services.learner.rmax import RMaxModel

        self.model = RMaxModel(spec, known_count=cfg.known_count)

    def absorb(self, batch: list[Transition]) -> bool:
        changed = False
        for t in batch:
            changed |= self.model.add(t)
        return changed

    def snapshot(self) -> dict[str, Any]:
        return self.model.snapshot().to_dict()


def _with_options(cls: type, spec: EnvSpec, cfg: LearnerConfig, **fixed: Any) -> Any:
    """Build ``cls(spec, **options)``; an option it does not take is named in the error."""
    import inspect

    params = inspect.signature(cls).parameters
    allowed = sorted(p for p in params if p not in {"spec", "seed", *fixed})
    for key in cfg.options:
        if key not in params or key in {"spec", "seed"}:
            raise ValueError(f"learner.options.{key}: unknown option for {cfg.agent} "
                             f"(allowed: {', '.join(allowed)})")
    try:
        return cls(spec, seed=cfg.seed, **{**cfg.options, **fixed})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"learner.options for {cfg.agent}: {exc}") from None


def make_agent(spec: EnvSpec, cfg: LearnerConfig) -> LearnerAgent:
    if cfg.agent == "rmax":
        return RMaxAgent(spec, cfg)
    if cfg.agent == "qlearning":
        from services.learner.qlearning import QLearningAgent

        return _with_options(QLearningAgent, spec, cfg)
    if cfg.agent == "sarsa":
        from services.learner.sarsa import SarsaLambdaAgent

        return _with_options(SarsaLambdaAgent, spec, cfg)
    if cfg.agent == "dyna":
        from services.learner.dyna import DynaAgent

        return _with_options(DynaAgent, spec, cfg)
    if cfg.agent == "texplore":
        from services.learner.texplore_agent import TexploreAgent

        return TexploreAgent(spec, cfg)
    raise ValueError(f"learner.agent: unknown agent {cfg.agent!r}")
