"""Transitions of a uniformly random policy in a built-in env: data for fitting a model
offline (tests, the sharded-learner and model benchmarks), episodes restarted as they end."""

from __future__ import annotations

import numpy as np

from services.env.registry import make_env
from shared.description import EnvSpec
from shared.transition import Transition


def random_transitions(env_name: str, n: int, seed: int = 0) -> tuple[EnvSpec, list[Transition]]:
    """``n`` steps of uniformly random actions in ``env_name`` and its spec."""
    env = make_env(env_name, {}, seed)
    rng = np.random.default_rng(seed)
    s, _ = env.reset(seed=seed)
    out = []
    for _ in range(n):
        a = int(rng.integers(env.spec.num_actions))
        s2, r, terminal, truncated, _ = env.step(a)
        out.append(Transition(np.asarray(s, float), a, float(r), np.asarray(s2, float),
                              bool(terminal), bool(truncated)))
        s = env.reset()[0] if terminal or truncated else s2
    return env.spec, out
