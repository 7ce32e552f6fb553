"""The interface every model learner (or model-free agent) offers the learner service."""

from __future__ import annotations

from typing import Any, Protocol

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


def absorb(agent: LearnerAgent, batch: list[Transition]) -> bool:
    """``agent`` learns ``batch`` in order; True when its model changed. An agent with
    ``end_episode`` (SARSA pairs each experience with the next one's action) has each
    episode cut by the step cap closed explicitly."""
    end_episode = getattr(agent, "end_episode", None)
    if end_episode is None:
        return agent.absorb(batch)
    changed, part = False, []
    for t in batch:
        part.append(t)
        if t.truncated:
            changed |= agent.absorb(part)
            changed |= bool(end_episode())
            part = []
    if part:
        changed |= agent.absorb(part)
    return changed
