"""TEXPLORE's model learner behind the learner service's interface, and its options."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

from services.learner.shards import shard_outputs
from services.learner.texplore import TexploreModel
from shared.description import EnvSpec
from shared.options import option
from shared.transition import Transition


@dataclass(frozen=True)
class TexploreOptions:
    """TEXPLORE's random-forest model (learner.options)."""

    n_trees: int = option(5, "trees per forest (each output has its own forest)", ge=1)
    skip_prob: float = option(0.2, "chance a tree skips an experience entirely", ge=0, le=1)
    bag_prob: float = option(0.55, "chance a tree takes an experience it does not skip",
                             ge=0, le=1)
    relative: bool = option(True, "predict each feature's change (s2 - s), not s2 itself")
    history: int = option(0, "last k actions in the model's input (planner.history the same)",
                          ge=0, le=16)
    m5: Literal["auto", "none", "all"] = option(
        "auto", "M5 regression trees for continuous features (auto), none, or every feature")
    continuous_reward: bool | None = option(
        None, "an M5 forest for the reward (none: when the env declares it real-valued)")
    smooth_k: float = option(0.0, "M5 smoothing constant (0: none)", ge=0)
    leaf_shrink: float = option(0.0, "C4.5 leaves shrunk towards their parents with this "
                                     "weight (0: raw counts)", ge=0)
    joint: bool = option(False, "the state's change learned as one outcome, not per feature "
                                "(discrete features only)")
    relations: bool | None = option(
        None, "the env's declared relations (its objects) as extra 0/1 inputs of every tree "
              "(none: when the env declares objects)")
    relation_ties: bool = option(True, "with relations: a relation's test wins an exact tie "
                                       "with a raw input's in the C4.5 trees")


class TexploreAgent:
    name = "texplore"
    model_kind: ClassVar[str] = "forest"
    Options: ClassVar[type] = TexploreOptions

    @staticmethod
    def check_env(spec: EnvSpec, options: TexploreOptions) -> None:
        """ValueError before anything starts when the env lacks what the options need."""
        if options.relations and spec.objects is None:
            raise ValueError(f"learner.options.relations = true needs an env whose description "
                             f"declares objects and relations (taxi does); {spec.name} declares "
                             "none: set relations = false")

    def __init__(self, spec: EnvSpec, options: TexploreOptions, seed: int = 0) -> None:
        kwargs: dict[str, Any] = asdict(options)
        # Unless told, regress the reward when the env says it is real-valued.
        if kwargs["continuous_reward"] is None:
            kwargs["continuous_reward"] = spec.reward_continuous
        # Relations an env declares are knowledge of its dynamics the trees can test
        # (where a pickup works in Taxi) instead of learning cell by cell.
        if kwargs["relations"] is None:
            kwargs["relations"] = spec.objects is not None
        try:
            self.model = TexploreModel(spec, seed=seed, **kwargs)
        except ValueError as exc:
            raise ValueError(f"learner.options: {exc}") from None

    def shard(self, shard: int, shards: int) -> list[int]:
        """Train only shard ``shard`` of ``shards``'s outputs (a sharded learner's part);
        the outputs it trains."""
        outputs = shard_outputs(self.model.trained_outputs(), shard, shards)
        self.model.train_only(outputs)
        self.part_outputs = outputs
        return outputs

    def absorb(self, batch: list[Transition]) -> bool:
        if not batch:
            return False
        self.model.add_batch(batch)
        return True

    def snapshot(self) -> dict[str, Any]:
        return self.model.snapshot().to_dict()
