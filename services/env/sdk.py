"""Bring your own environment: the few things a user's env needs from rtmba.

A user's env is a class with ``reset``/``step`` and a ``spec`` (see
:class:`services.env.base.Environment`), or any gymnasium env. This module builds the spec
concisely (:func:`describe`), serves an env on the bus in one call (:func:`serve`), reads a
seed-experience file (:func:`read_seeds`) and checks what an env produces against its spec
(:func:`observation_problem`, used by the env service)::

    from services.env.sdk import Environment, describe, serve

    class Corridor(Environment):
        spec = describe("corridor", actions=["left", "right"], features={"cell": (0, 5)},
                        reward=(-1, 10), stochastic=False)
        ...

    serve(Corridor(), run="demo", connect="tcp/127.0.0.1:7447")

See docs/own-env.md for the whole tutorial.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from services.env.base import Environment
from services.env.env_spec import (
    DescriptionError,
    check_spec,
    describe,
    observation_problem,
    reward_problem,
)
from services.env.plugins import as_environment
from services.env.seeds import read_seeds
from services.env.service import serve as serve_env
from shared.config import BusConfig, EnvConfig
from shared.description import EnvSpec, FeatureSpec, RewardModel
from shared.structure import ActionStructure, ObjectSpec, ObjectView, RelationSpec, Term
from shared.transition import Transition

__all__ = ["Environment", "EnvSpec", "FeatureSpec", "RewardModel", "Transition",
           "DescriptionError", "ActionStructure", "ObjectSpec", "ObjectView", "RelationSpec",
           "Term",
           "describe", "check_spec", "observation_problem", "reward_problem", "read_seeds",
           "serve"]


def serve(
    env: Any,
    *,
    run: str = "default",
    connect: str | Sequence[str] = "tcp/127.0.0.1:7447",
    mode: Literal["lockstep", "free"] = "lockstep",
    rate_hz: float = 10.0,
    max_steps: int = 1000,
    episodes: int | None = None,
    env_id: str = "env0",
    seed: int = 0,
    seeds_file: str | Path | None = None,
    run_dir: str | Path | None = None,
    **gym_options: Any,
) -> None:
    """Serve ``env`` (an rtmba Environment or a gymnasium env) on the bus until stopped
    (SIGINT/SIGTERM) or ``episodes`` are done. Blocks; call it from the main thread.

    ``gym_options`` (``ranges``, ``bins``, ``decode``, ``reward_range``, ...) go to
    :class:`services.env.gym_adapter.GymEnv` when ``env`` is a gymnasium env.
    """
    environment = as_environment(env, gym_options, origin="serve()")
    endpoints = [connect] if isinstance(connect, str) else list(connect)
    cfg = EnvConfig(id=env_id, name=environment.spec.name[:128], mode=mode, rate_hz=rate_hz,
                    max_steps=max_steps, episodes=episodes, seed=seed,
                    seeds_file=str(seeds_file) if seeds_file is not None else None)
    if cfg.seeds_file is not None:
        read_seeds(cfg.seeds_file, environment.spec)  # fail here, not in the service
    serve_env(environment, cfg, run, BusConfig(connect=endpoints),
              str(run_dir) if run_dir is not None else None)
