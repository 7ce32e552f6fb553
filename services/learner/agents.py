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


def make_agent(spec: EnvSpec, cfg: LearnerConfig) -> LearnerAgent:
    if cfg.agent == "rmax":
        return RMaxAgent(spec, cfg)
    if cfg.agent == "texplore":
        from services.learner.texplore_agent import TexploreAgent

        return TexploreAgent(spec, cfg)
    raise ValueError(f"learner.agent: unknown agent {cfg.agent!r}")
