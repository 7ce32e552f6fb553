"""pydantic models of every message on the bus.

Each message carries ``v`` (schema version), ``kind`` and ``run``. Structural checks
(types, finiteness, shapes) live here; checks that need context (state length against
the env's description, action range) live in :mod:`shared.validation`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, model_validator

from shared.description import EnvSpec
from shared.grid import Grid
from shared.keys import valid_name

SCHEMA_VERSION = 1


def _finite_float(x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise ValueError(f"expected a number, got {type(x).__name__}")
    value = float(x)
    if not math.isfinite(value):
        raise ValueError(f"number must be finite, got {value}")
    return value


FiniteFloat = Annotated[float, BeforeValidator(_finite_float)]


def _seqs_by_id(x: Any) -> dict[str, int]:
    """Sequence numbers by actor or env id (a fleet's), each id a valid key chunk."""
    if not isinstance(x, dict):
        raise ValueError(f"expected a map of id to sequence number, got {type(x).__name__}")
    if len(x) > 1024:
        raise ValueError(f"{len(x)} ids, more than 1024")
    out: dict[str, int] = {}
    for key, value in x.items():
        if not isinstance(key, str) or not valid_name(key):
            raise ValueError(f"id {key!r} must be 1-64 letters, digits, '_', '-' or '.'")
        if isinstance(value, bool) or not isinstance(value, int) or value < -1:
            raise ValueError(f"sequence number of {key!r} must be an integer >= -1")
        out[key] = value
    return out


SeqsById = Annotated[dict[str, int], BeforeValidator(_seqs_by_id)]


def _state_vector(x: Any) -> list[float]:
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if not isinstance(x, (list, tuple)):
        raise ValueError(f"state must be a list of numbers, got {type(x).__name__}")
    if len(x) > 4096:
        raise ValueError(f"state has {len(x)} features, more than 4096")
    return [_finite_float(v) for v in x]


StateVector = Annotated[list[float], BeforeValidator(_state_vector)]


def _ndarray(x: Any) -> np.ndarray:
    if isinstance(x, list):
        x = np.asarray(x)
    if not isinstance(x, np.ndarray):
        raise ValueError(f"expected an array, got {type(x).__name__}")
    if x.dtype.kind == "f" and not np.all(np.isfinite(x)):
        raise ValueError("array contains NaN or infinity")
    return x


NDArray = Annotated[
    np.ndarray, BeforeValidator(_ndarray), PlainSerializer(lambda a: a, return_type=Any)
]


class Message(BaseModel):
    """Common envelope."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, frozen=False)
    KIND: ClassVar[str] = ""

    v: int = SCHEMA_VERSION
    kind: str = ""
    run: str = Field(min_length=1, max_length=128)

    @model_validator(mode="before")
    @classmethod
    def _fill_kind(cls, data: Any) -> Any:
        if isinstance(data, dict) and "kind" not in data:
            data = {**data, "kind": cls.KIND}
        return data

    @model_validator(mode="after")
    def _check_envelope(self) -> Message:
        if self.v != SCHEMA_VERSION:
            raise ValueError(f"schema version {self.v} is not {SCHEMA_VERSION}")
        if self.kind != self.KIND:
            raise ValueError(f"kind {self.kind!r} where {self.KIND!r} was expected")
        return self


class Description(Message):
    """An environment's spec plus how it is served on the bus."""

    KIND: ClassVar[str] = "description"
    env_id: str = Field(min_length=1, max_length=64)
    spec: EnvSpec
    max_steps: int = Field(default=1000, ge=1)
    mode: Literal["lockstep", "free"] = "lockstep"
    rate_hz: float | None = None


class Observation(Message):
    """One env step's outcome. ``reward`` and ``last_action`` belong to the transition
    that led here; at step 0 of an episode they are 0 and None."""

    KIND: ClassVar[str] = "observation"
    env_id: str
    seq: int = Field(ge=0)
    episode: int = Field(ge=0)
    step: int = Field(ge=0)
    state: StateVector
    reward: FiniteFloat = 0.0
    terminated: bool = False
    truncated: bool = False
    last_action: int | None = None
    t: FiniteFloat = 0.0


class Action(Message):
    KIND: ClassVar[str] = "action"
    actor_id: str
    seq: int = Field(ge=0, description="seq of the observation this action answers")
    action: int = Field(ge=0)
    model_version: int = -1
    policy_version: int = -1
    fallback: bool = False
    t: FiniteFloat = 0.0


class Experience(Message):
    KIND: ClassVar[str] = "experience"
    actor_id: str
    seq: int = Field(ge=0)
    episode: int = Field(ge=0)
    step: int = Field(ge=0)
    s: StateVector
    a: int = Field(ge=0)
    r: FiniteFloat
    s2: StateVector
    terminal: bool
    truncated: bool = False
    seed: bool = False
    model_version: int = Field(default=-1, description="model the action came from (-1: none)")
    obs_seq: int = Field(default=-1, ge=-1,
                         description="the env's seq of the observation s2 arrived in (-1: none)")
    env_id: str = Field(default="", max_length=64,
                        description="the env it happened in (a fleet's learner tracks each)")

    @model_validator(mode="after")
    def _same_length(self) -> Experience:
        if len(self.s) != len(self.s2):
            raise ValueError(f"s has {len(self.s)} features but s2 has {len(self.s2)}")
        return self


class ExperienceBatch(Message):
    """Reply to a range query on an actor's experience log, or a set of seed transitions."""

    KIND: ClassVar[str] = "experience_batch"
    source: str
    experiences: list[Experience] = Field(max_length=100_000)


# The fields an Experience fills in when a record leaves them out, as model_dump gives them.
_EXPERIENCE_DEFAULTS: dict[str, Any] = {
    name: field.get_default(call_default_factory=True)
    for name, field in Experience.model_fields.items() if not field.is_required()
}
_EXPERIENCE_FIELDS = frozenset(Experience.model_fields)


def experience_batch_wire(run: str, source: str, actor_id: str, env_id: str,
                          records: list[dict[str, Any]]) -> dict[str, Any]:
    """An ExperienceBatch of an actor's own log records in its wire form: what
    ``ExperienceBatch(...).model_dump()`` gives, without a model built and dumped per
    experience (2,000 of them, a range reply, hold the actor's interpreter for tens of
    milliseconds that way, a tenth of it this way). The records were made by the actor
    from validated observations and the receiver validates the batch; a record with a
    field no Experience has is refused here (ValueError)."""
    experiences = []
    for record in records:
        if not _EXPERIENCE_FIELDS.issuperset(record):
            unknown = sorted(set(record) - _EXPERIENCE_FIELDS)
            raise ValueError(f"not an experience record: fields {unknown}")
        experiences.append({**_EXPERIENCE_DEFAULTS, **record, "v": SCHEMA_VERSION,
                            "kind": Experience.KIND, "run": run, "actor_id": actor_id,
                            "env_id": env_id})
    return {"v": SCHEMA_VERSION, "kind": ExperienceBatch.KIND, "run": run, "source": source,
            "experiences": experiences}


class ModelSnapshot(Message):
    """A learner's model. ``model`` is None when it did not change since ``version``;
    the message then only reports progress (``experience_seq``)."""

    KIND: ClassVar[str] = "model"
    learner_id: str
    agent: str
    version: int = Field(ge=0)
    experience_seq: int = Field(ge=-1, description="highest contiguous actor seq learned")
    learned: int = Field(ge=0)
    obs_seq: int = Field(default=-1, ge=-1, description="the newest env observation whose "
                         "transition is learned (-1: none): a budgeted planner plans from a "
                         "root once the model has learned the step into it")
    experience_seqs: SeqsById = Field(default_factory=dict, description="highest contiguous "
                                      "seq learned by actor (a fleet's; experience_seq is the "
                                      "highest of them)")
    obs_seqs: SeqsById = Field(default_factory=dict, description="obs_seq by env")
    # A sharded learner's part (docs/architecture.md): shard i of S trains some outputs'
    # forests on every experience; parts that learned the same data combine.
    shard: int = Field(default=0, ge=0, description="which shard of the learner this is")
    shards: int = Field(default=1, ge=1, le=1024, description="the learner's shards (1: the "
                        "whole model)")
    outputs: list[int] = Field(default_factory=list, max_length=4096, description="the "
                               "model's outputs this part carries (empty: all of them)")
    model: dict[str, Any] | None = None
    t: FiniteFloat = 0.0

    @model_validator(mode="after")
    def _part(self) -> ModelSnapshot:
        if self.shard >= self.shards:
            raise ValueError(f"shard {self.shard} of {self.shards}: shards are numbered 0 to "
                             f"{self.shards - 1}")
        if self.shards > 1 and not self.outputs:
            raise ValueError(f"shard {self.shard} of {self.shards} names no outputs")
        if any(o < 0 for o in self.outputs) or len(set(self.outputs)) != len(self.outputs):
            raise ValueError("outputs must be distinct output indices >= 0")
        return self


class Policy(Message):
    """Action values for some states. ``full`` replaces the receiver's table; otherwise
    rows are merged in."""

    KIND: ClassVar[str] = "policy"
    planner_id: str
    version: int = Field(ge=0)
    model_version: int = -1
    experience_seq: int = -1
    root_seq: int = -1
    root_env: str = Field(default="", max_length=64, description="the env root_seq is of "
                          "(a planner serving a fleet plans from each actor's state)")
    experience_seqs: SeqsById = Field(default_factory=dict,
                                      description="the model's experience_seqs")
    rollouts: int = Field(default=0, ge=0)
    complete: bool = Field(default=False, description="values converged (value iteration)")
    full: bool = False
    states: NDArray
    q: NDArray
    # A grid policy (``Grid.to_dict()``): q holds one row per grid node in C order and the
    # receiver interpolates it at any state; states then has no rows.
    grid: dict[str, Any] | None = None
    t: FiniteFloat = 0.0

    @model_validator(mode="after")
    def _shapes(self) -> Policy:
        if self.states.ndim != 2 or self.q.ndim != 2:
            raise ValueError("states and q must be 2-D")
        if self.grid is not None:
            grid = Grid.from_dict(self.grid)
            if self.states.shape[0] != 0:
                raise ValueError("a grid policy lists no states")
            if self.q.shape[0] != grid.size:
                raise ValueError(f"a grid of {grid.size} nodes but {self.q.shape[0]} rows of "
                                 "action values")
            if self.states.shape[1] != grid.dim:
                raise ValueError(f"a {grid.dim}-D grid for {self.states.shape[1]}-D states")
            return self
        if self.states.shape[0] != self.q.shape[0]:
            raise ValueError(
                f"{self.states.shape[0]} states but {self.q.shape[0]} rows of action values"
            )
        return self


class Metrics(Message):
    KIND: ClassVar[str] = "metrics"
    service: str
    id: str
    values: dict[str, Any]


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls
    for cls in (
        Description,
        Observation,
        Action,
        Experience,
        ExperienceBatch,
        ModelSnapshot,
        Policy,
        Metrics,
    )
}
