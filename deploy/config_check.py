"""A run's config checked against its env and agent before any process starts: the env
built once (and the seeds file read), the agent's options resolved against the env's
description and written in full, and the learner built once so that a part that refuses
the env says so first. ``rtmba run --local`` calls :func:`checked` itself; a run on the
bus calls it in a child process (:mod:`deploy.check_apart`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from services.agents import agent, make_learner, resolve
from services.env.registry import make_env
from services.env.seeds import read_seeds
from shared.config import Config, ConfigError, build
from shared.options import OptionError


def checked(config: Config, planner_chosen: str | None) -> tuple[Config, str]:
    """``config`` with the env built once to check it, the seeds file read, and the agent's
    options resolved against the env and written in full, and why the env's description
    chose its planner ("" when it did not); ConfigError says what to fix."""
    env = make_env(config.env.name, config.env.options, config.env.seed)
    try:
        if config.env.seeds_file:
            read_seeds(config.env.seeds_file, env.spec)
        resolved = resolve(config, env.spec, planner_chosen, _own_description(config))
        viewed = _with_view(config, resolved.env_presets)
        if viewed is not config:  # the description chose how the agent sees the state
            config = viewed
            _close(env)
            env = make_env(config.env.name, config.env.options, config.env.seed)
        # Built once here, so a part that refuses this env says so before any process.
        make_learner(env.spec, config.learner.model_copy(
            update={"options": resolved.tables()[0]}))
        if config.run.learner_shards > 1:  # as the last shard, which trains the fewest
            shards = config.run.learner_shards
            try:
                make_learner(env.spec, config.learner.model_copy(update={
                    "options": resolved.tables()[0], "shard": shards - 1, "shards": shards}))
            except ValueError as exc:
                raise ValueError(f"--learner-shards (run.learner_shards) {shards}: {exc}") \
                    from None
    except (OptionError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    finally:
        _close(env)
    learner_table, planner_table = resolved.tables()
    data = config.model_dump(exclude_none=True)
    data["learner"]["options"] = learner_table
    data["planner"]["options"] = planner_table
    if resolved.planner is not None:
        data["planner"]["algorithm"] = resolved.planner
    _apply_real_action_rule(data["actor"], resolved.planner_options)
    return build(data, "rtmba run"), resolved.planner_why


# The env options that change how the agent sees the state, not the env itself.
VIEW_OPTIONS = ("bins", "bin_align")


def _own_description(config: Config) -> Any:
    """The env's own description when the user's options bin its state (None otherwise):
    TEXPLORE's defaults follow what the env is, not the view the user chose of it (binned
    Mountain Car is still a continuous task with a goal, not a small discrete one)."""
    options = dict(config.env.options or {})
    if not any(key in options for key in VIEW_OPTIONS) \
            or agent(config.learner.agent).planner_by_env_path is None:
        return None  # no view to see through, or no defaults that depend on the env
    try:
        own = make_env(config.env.name, {k: v for k, v in options.items()
                                         if k not in VIEW_OPTIONS}, config.env.seed)
    except ValueError:
        return None  # an env that cannot be built unbinned: the view is all there is
    try:
        return own.spec
    finally:
        _close(own)


def _with_view(config: Config, presets: Mapping[str, str]) -> Config:
    """``config`` with the env options the description's choice needs, unless the user set
    any of them (then the user's view of the state stands, whole)."""
    options = dict(config.env.options or {})
    if not presets or any(key in options for key in presets):
        return config
    env = config.env.model_copy(update={"options": {**presets, **options}})
    return config.model_copy(update={"env": env})


def _close(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        close()


def _apply_real_action_rule(actor: dict[str, Any], planner_options: Any) -> None:
    """A planner exploration that explores through the real action (TEXPLORE's epsilon,
    boltzmann) sets the actor's choice, where every real action is made, in real time and
    budgeted, on the bus and in one process. ConfigError when the actor was told otherwise."""
    rule_of = getattr(planner_options, "real_action_rule", None)
    rule = rule_of() if rule_of is not None else None
    if rule is None:
        return
    told = actor.get("exploration", "greedy")
    if told not in ("greedy", rule.exploration):
        raise ConfigError(f"planner.options exploration {rule.exploration} chooses the real "
                          f"action, but actor.exploration is {told}: set one of them")
    actor.update(exploration=rule.exploration, epsilon=rule.epsilon, tau=rule.tau)
