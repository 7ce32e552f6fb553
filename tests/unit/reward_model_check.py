"""One check for every env that declares its reward and termination (``reward_model``):
the declared expressions give, on transitions the env really made, the rewards and ends
it gave."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np


def steps_from(env: Any, starts: Iterable[Any], seed: int = 0) -> dict[str, np.ndarray]:
    """One step of ``env`` from each start state (``env.set_state``), a uniform random
    action each: the transitions' x, a, y, reward and end as arrays."""
    rng = np.random.default_rng(seed)
    xs, acts, ys, rewards, ends = [], [], [], [], []
    for s in starts:
        env.set_state(s)
        a = int(rng.integers(env.spec.num_actions))
        s2, r, term, _, _ = env.step(a)
        for v, store in ((s, xs), (a, acts), (s2, ys), (r, rewards), (term, ends)):
            store.append(v)
    return {"x": np.array(xs), "a": np.array(acts), "y": np.array(ys),
            "reward": np.array(rewards, dtype=np.float64), "end": np.array(ends, dtype=bool)}


def assert_reward_model_matches(env: Any, steps: dict[str, np.ndarray]) -> None:
    model = env.spec.reward_model
    assert model is not None
    reward, terminal = model.evaluate(steps["x"], steps["a"], steps["y"])
    assert np.allclose(reward, steps["reward"], rtol=0, atol=1e-9)
    assert np.array_equal(terminal, steps["end"].astype(float))
