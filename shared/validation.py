"""Checks that need context: the env's spec. Each returns ``"reason: detail"`` or None."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from shared.description import EnvSpec
from shared.messages import Action, Experience, ExperienceBatch, Observation, Policy
from shared.transition import Transition


def action_check(num_actions: int) -> Callable[[Action], str | None]:
    def check(msg: Action) -> str | None:
        if not 0 <= msg.action < num_actions:
            return f"out_of_range_action: action {msg.action} is not in 0..{num_actions - 1}"
        return None

    return check


def _state_reason(spec: EnvSpec, state: Sequence[float], what: str) -> str | None:
    if len(state) != spec.dim:
        return f"wrong_dimension: {what} has {len(state)} features, the env has {spec.dim}"
    problem = spec.state_problem(state)
    if problem is not None:
        return f"out_of_range_state: {what}: {problem}"
    return None


def observation_check(spec: EnvSpec) -> Callable[[Observation], str | None]:
    def check(msg: Observation) -> str | None:
        if msg.last_action is not None and not 0 <= msg.last_action < spec.num_actions:
            return f"out_of_range_action: last_action {msg.last_action}"
        return _state_reason(spec, msg.state, "state")

    return check


def experience_check(spec: EnvSpec) -> Callable[[Experience], str | None]:
    def check(msg: Experience) -> str | None:
        if not 0 <= msg.a < spec.num_actions:
            return f"out_of_range_action: a={msg.a} is not in 0..{spec.num_actions - 1}"
        return _state_reason(spec, msg.s, "s") or _state_reason(spec, msg.s2, "s2")

    return check


def experience_batch_check(spec: EnvSpec) -> Callable[[ExperienceBatch], str | None]:
    """A live batch from one actor: every experience valid and that actor's own.
    One bad experience rejects the batch; a genuine actor's log still holds them all."""
    single = experience_check(spec)

    def check(msg: ExperienceBatch) -> str | None:
        for i, exp in enumerate(msg.experiences):
            if exp.actor_id != msg.source:
                return (f"invalid: experiences[{i}] is from actor {exp.actor_id!r}, "
                        f"the batch from {msg.source!r}")
            problem = single(exp)
            if problem is not None:
                reason, _, detail = problem.partition(":")
                return f"{reason}: experiences[{i}]: {detail.strip()}"
        return None

    return check


def policy_check(spec: EnvSpec) -> Callable[[Policy], str | None]:
    def check(msg: Policy) -> str | None:
        if msg.states.shape[1] != spec.dim:
            return f"wrong_dimension: policy states have {msg.states.shape[1]} features"
        if msg.q.shape[1] != spec.num_actions:
            return f"wrong_dimension: policy has {msg.q.shape[1]} actions, env {spec.num_actions}"
        return None

    return check


# The learner's checkpoint names seed experiences by this source in place of an actor id.
SEED_SOURCE = "seeds"


def transitions_to_experiences(seeds: Sequence[Transition], run: str,
                               source: str) -> list[Experience]:
    return [
        Experience(run=run, actor_id=source, seq=i, episode=0, step=0,
                   s=np.asarray(t.s, dtype=np.float64).tolist(), a=int(t.a), r=float(t.r),
                   s2=np.asarray(t.s2, dtype=np.float64).tolist(), terminal=bool(t.terminal),
                   seed=True)
        for i, t in enumerate(seeds)
    ]


def experience_to_transition(e: Experience | dict[str, Any]) -> Transition:
    """A seed experience stands alone, a one-step episode: no actions before or after it
    (``truncated``), so a model with an action history never chains seeds together."""
    if isinstance(e, dict):
        alone = bool(e.get("truncated", False)) or e.get("actor_id") == SEED_SOURCE
        return Transition(np.asarray(e["s"], dtype=np.float64), int(e["a"]), float(e["r"]),
                          np.asarray(e["s2"], dtype=np.float64), bool(e["terminal"]), alone)
    return Transition(np.asarray(e.s, dtype=np.float64), e.a, e.r,
                      np.asarray(e.s2, dtype=np.float64), e.terminal, e.truncated or e.seed)
