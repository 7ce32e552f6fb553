"""TEXPLORE's model learner behind the learner service's interface."""

from __future__ import annotations

from typing import Any

from shared.config import LearnerConfig, typed_options
from shared.description import EnvSpec
from shared.transition import Transition

# learner.options keys and their types; anything else is refused by name.
OPTIONS: dict[str, type] = {"n_trees": int, "skip_prob": float, "bag_prob": float,
                            "relative": bool, "history": int, "m5": str,
                            "continuous_reward": bool, "smooth_k": float, "leaf_shrink": float,
                            "joint": bool}
# m5: "auto" (M5 regression trees for features marked discrete=False), "none", "all";
# continuous_reward: an M5 forest for the reward too; smooth_k: M5 smoothing (0: none);
# leaf_shrink: C4.5 leaves' distributions shrunk towards their parents' with weight k;
# joint: the state's change learned as one outcome (discrete features only).


def parse_options(raw: dict[str, Any]) -> dict[str, Any]:
    out = typed_options(raw, OPTIONS, "learner.options", "texplore")
    if "n_trees" in out and out["n_trees"] < 1:
        raise ValueError("learner.options.n_trees: must be at least 1")
    if out.get("m5", "auto") not in ("auto", "none", "all"):
        raise ValueError(f"learner.options.m5: {out['m5']!r} is not one of auto, none, all")
    if out.get("history", 0) < 0:
        raise ValueError("learner.options.history: must be >= 0")
    if out.get("leaf_shrink", 0.0) < 0:
        raise ValueError("learner.options.leaf_shrink: must be >= 0")
    for key in ("skip_prob", "bag_prob"):
        if key in out and not 0.0 <= out[key] <= 1.0:
            raise ValueError(f"learner.options.{key}: must be in [0, 1]")
    return out


class TexploreAgent:
    name = "texplore"

    def __init__(self, spec: EnvSpec, cfg: LearnerConfig) -> None:
        from services.learner.texplore import TexploreModel

        opts = parse_options(cfg.options)
        # Unless told, regress the reward when the env says it is real-valued.
        opts.setdefault("continuous_reward", spec.reward_continuous)
        self.model = TexploreModel(spec, seed=cfg.seed, **opts)

    def absorb(self, batch: list[Transition]) -> bool:
        if not batch:
            return False
        self.model.add_batch(batch)
        return True

    def snapshot(self) -> dict[str, Any]:
        return self.model.snapshot().to_dict()
