"""What every subscriber in rtmba parses, as fuzz targets: (name, message type, context
check, a valid example). Used by test_fuzz.py (hypothesis) and benchmarks/fuzz.py."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from services.env.taxi import Taxi
from services.learner.rmax import RMaxModel
from shared.bus import Rejected, parse_message
from shared.messages import (
    SCHEMA_VERSION,
    Action,
    ExperienceBatch,
    Message,
    ModelSnapshot,
    Observation,
    Policy,
)
from shared.snapshots.tabular import TabularModel
from shared.transition import Transition
from shared.validation import (
    action_check,
    experience_batch_check,
    observation_check,
    policy_check,
)

RUN = "fuzz"
SPEC = Taxi().spec


def _rmax_model() -> dict[str, Any]:
    model = RMaxModel(SPEC, known_count=1)
    s = np.array([0.0, 0.0, 0.0, 1.0])
    for a in range(6):
        model.add(Transition(s, a, -1.0, np.array([1.0, 0.0, 0.0, 1.0]), False))
    return model.snapshot().to_dict()


def _texplore_model() -> dict[str, Any]:
    from services.learner.texplore import TexploreModel

    model = TexploreModel(SPEC, seed=1)
    s = np.array([0.0, 0.0, 0.0, 1.0])
    model.add_batch([Transition(s, a, -1.0, np.array([1.0, 0.0, 0.0, 1.0]), False)
                     for a in range(6)])
    return model.snapshot().to_dict()


def _exp(seq: int) -> dict[str, Any]:
    return {"v": SCHEMA_VERSION, "kind": "experience", "run": RUN, "actor_id": "actor0",
            "seq": seq, "episode": 0, "step": seq, "s": [0.0, 0.0, 0.0, 1.0], "a": 1,
            "r": -1.0, "s2": [1.0, 0.0, 0.0, 1.0], "terminal": False}


TARGETS: list[tuple[str, type[Message], Callable[[Any], str | None] | None, dict[str, Any]]] = [
    ("env/action", Action, action_check(SPEC.num_actions),
     {"v": SCHEMA_VERSION, "kind": "action", "run": RUN, "actor_id": "a", "seq": 3,
      "action": 2}),
    ("actor+planner/observation", Observation, observation_check(SPEC),
     {"v": SCHEMA_VERSION, "kind": "observation", "run": RUN, "env_id": "env0", "seq": 3,
      "episode": 0, "step": 1, "state": [1.0, 2.0, 0.0, 3.0], "reward": -1.0,
      "last_action": 0}),
    ("actor/policy", Policy, policy_check(SPEC),
     {"v": SCHEMA_VERSION, "kind": "policy", "run": RUN, "planner_id": "p", "version": 1,
      "states": np.zeros((2, 4)), "q": np.ones((2, 6)), "full": True}),
    ("learner/experience", ExperienceBatch, experience_batch_check(SPEC),
     {"v": SCHEMA_VERSION, "kind": "experience_batch", "run": RUN, "source": "actor0",
      "experiences": [_exp(0)]}),
    ("learner/experience_batch", ExperienceBatch, None,
     {"v": SCHEMA_VERSION, "kind": "experience_batch", "run": RUN, "source": "actor0",
      "experiences": [_exp(0), _exp(1)]}),
    ("planner/model", ModelSnapshot, None,
     {"v": SCHEMA_VERSION, "kind": "model", "run": RUN, "learner_id": "l", "agent": "rmax",
      "version": 2, "experience_seq": 5, "learned": 6, "model": _rmax_model()}),
    ("planner/model(texplore)", ModelSnapshot, None,
     {"v": SCHEMA_VERSION, "kind": "model", "run": RUN, "learner_id": "l",
      "agent": "texplore", "version": 2, "experience_seq": 5, "learned": 6,
      "model": _texplore_model()}),
]


def deliver(payload: bytes, msg_type: type[Message],
            check: Callable[[Any], str | None] | None) -> str:
    """What a subscriber does with ``payload``: 'accepted' or 'rejected:<reason>'.
    Any other exception is a crash and propagates. Model bodies go through the
    planner's own loader, as in the planner service."""
    try:
        msg = parse_message(payload, msg_type, RUN, check)
    except Rejected as exc:
        return f"rejected:{exc.reason}"
    if isinstance(msg, ModelSnapshot) and msg.model is not None:
        from shared.forest.format import ForestSnapshot

        loader = ForestSnapshot if msg.agent == "texplore" else TabularModel
        try:
            loader.from_dict(msg.model)
        except ValueError:
            return "rejected:invalid_model"
    return "accepted"


def mutate(valid: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One random change to a valid message: a field replaced, removed or added."""
    out = dict(valid)
    keys = list(out)
    choice = rng.integers(4)
    weird: list[Any] = [None, -1, 2**70, float("nan"), float("inf"), "x" * 50, b"\x00\x01",
                        [], [1.0] * 5, {"a": 1}, np.full((3, 3), np.nan), True, 1e308,
                        np.zeros((0, 4)), [[1.0, 2.0]], -(2**63)]
    if choice == 0:
        out[keys[rng.integers(len(keys))]] = weird[rng.integers(len(weird))]
    elif choice == 1:
        out.pop(keys[rng.integers(len(keys))])
    elif choice == 2:
        out[f"extra{rng.integers(5)}"] = weird[rng.integers(len(weird))]
    else:
        key = keys[rng.integers(len(keys))]
        if isinstance(out[key], dict):  # reach into a nested model body
            inner = dict(out[key])
            if inner:
                ik = list(inner)[rng.integers(len(inner))]
                inner[ik] = weird[rng.integers(len(weird))]
            out[key] = inner
        elif isinstance(out[key], list) and out[key]:
            lst = list(out[key])
            lst[rng.integers(len(lst))] = weird[rng.integers(len(weird))]
            out[key] = lst
    return out
