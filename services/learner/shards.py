"""Which of a model's outputs each learner shard trains.

A sharded learner is S processes learning one model: every shard takes every experience,
and shard i trains the forests of every S-th trained output from the i-th (round robin, so
the shards' loads differ by at most one forest). Its snapshot carries those outputs only;
the planner puts the parts back together (:mod:`services.planner.model_parts`).
"""

from __future__ import annotations


def shard_outputs(trained: list[int], shard: int, shards: int) -> list[int]:
    """The outputs shard ``shard`` of ``shards`` trains, of the model's ``trained`` ones.

    ValueError when ``shards`` is not 1..len(trained) (every shard trains at least one
    output) or ``shard`` not 0..shards-1."""
    if not 1 <= shards <= len(trained):
        raise ValueError(f"{shards} learner shards for a model of {len(trained)} trained "
                         f"outputs: use 1 to {len(trained)} (each shard trains at least one "
                         "output's forest)")
    if not 0 <= shard < shards:
        raise ValueError(f"shard {shard} of {shards}: the shards are numbered 0 to "
                         f"{shards - 1}")
    return sorted(trained)[shard::shards]
