"""The planner's combiner of a sharded learner's parts: the newest consistent set, never a
mix of parts of different data."""

from __future__ import annotations

from typing import Any

from services.planner.model_parts import ModelParts
from shared.messages import ModelSnapshot


def part(shard: int, version: int, learned: int, shards: int = 2, body: bool = True,
         t: float = 0.0, **fields: Any) -> ModelSnapshot:
    """Shard ``shard``'s part: its body names its shard, version and data."""
    progress = {"experience_seqs": {"actor0": learned - 1}, "obs_seqs": {"env0": learned},
                **fields}
    return ModelSnapshot(
        run="r", learner_id=f"learner{shard}", agent="texplore", version=version,
        experience_seq=learned - 1, learned=learned, obs_seq=learned,
        shard=shard, shards=shards, outputs=[shard],
        model={"part": (shard, version, learned)} if body else None, t=t, **progress)


def joined(parts: list[tuple[dict[str, Any], list[int]]]) -> dict[str, Any]:
    """A stand-in for the forest combine: which parts went in, in shard order."""
    return {"parts": [(body["part"], outputs) for body, outputs in parts]}


def combiner() -> ModelParts:
    return ModelParts(combine=joined)


def test_an_unsharded_snapshot_passes_through() -> None:
    whole = ModelSnapshot(run="r", learner_id="learner0", agent="texplore", version=3,
                          experience_seq=4, learned=5, model={"x": 1})
    assert combiner().offer(whole) is whole


def test_a_full_set_of_the_same_data_combines() -> None:
    parts = combiner()
    assert parts.offer(part(0, 1, 10)) is None  # shard 1 has not sent its part yet
    combined = parts.offer(part(1, 4, 10))
    assert combined is not None and combined.shards == 1
    assert combined.model == {"parts": [((0, 1, 10), [0]), ((1, 4, 10), [1])]}
    assert combined.version == 5  # the parts' versions summed
    assert (combined.learned, combined.experience_seqs, combined.obs_seqs) == (
        10, {"actor0": 9}, {"env0": 10})
    # The same set again (a late joiner's query) gives nothing new.
    assert parts.offer(part(1, 4, 10)) is None


def test_parts_of_different_data_are_never_mixed() -> None:
    parts = combiner()
    assert parts.offer(part(0, 1, 10)) is None
    assert parts.offer(part(1, 1, 12)) is None  # another learned count
    other_actor = part(1, 2, 10, experience_seqs={"actor1": 9})
    assert parts.offer(other_actor) is None  # same count, other experiences
    combined = parts.offer(part(0, 2, 12))
    assert combined is not None
    assert combined.model == {"parts": [((0, 2, 12), [0]), ((1, 1, 12), [1])]}


def test_a_shard_behind_is_matched_with_the_others_older_parts() -> None:
    parts = combiner()
    # Shard 0 learned each batch: 10, 20, 30; shard 1 lagged and learned 20 and 30 at once.
    assert parts.offer(part(0, 1, 10)) is None
    assert parts.offer(part(0, 2, 20)) is None
    assert parts.offer(part(0, 3, 30)) is None
    combined = parts.offer(part(1, 1, 10))
    assert combined is not None and combined.learned == 10
    combined = parts.offer(part(1, 2, 30))
    assert combined is not None and combined.learned == 30
    assert combined.model == {"parts": [((0, 3, 30), [0]), ((1, 2, 30), [1])]}
    # An older consistent set than the one held is not handed on.
    assert parts.offer(part(1, 3, 20)) is None


def test_a_progress_report_reuses_the_shards_body() -> None:
    parts = combiner()
    parts.offer(part(0, 1, 10))
    parts.offer(part(1, 1, 10))
    # Both shards learned more without their models changing: no new body to load.
    assert parts.offer(part(0, 1, 11, body=False)) is None
    progress = parts.offer(part(1, 1, 11, body=False))
    assert progress is not None and progress.model is None and progress.learned == 11
    assert progress.version == 2
    # A model change in one shard gives a new body with that shard's new part.
    parts.offer(part(0, 2, 12))
    combined = parts.offer(part(1, 1, 12, body=False))
    assert combined is not None and combined.version == 3
    # (shard 1's body is still the one of its version 1)
    assert combined.model == {"parts": [((0, 2, 12), [0]), ((1, 1, 10), [1])]}


def test_three_shards_wait_for_the_third() -> None:
    parts = combiner()
    assert parts.offer(part(0, 1, 5, shards=3)) is None
    assert parts.offer(part(2, 1, 5, shards=3)) is None
    combined = parts.offer(part(1, 1, 5, shards=3))
    assert combined is not None and [o for _, o in combined.model["parts"]] == [[0], [1], [2]]


def test_parts_of_another_sharding_or_that_do_not_combine_are_refused() -> None:
    parts = combiner()
    parts.offer(part(0, 1, 10))
    assert parts.offer(part(1, 1, 10, shards=3)) is None
    assert "3 shards" in parts.refused[-1] or "of 2 shards" in parts.refused[-1]

    def failing(_parts: list[tuple[dict[str, Any], list[int]]]) -> dict[str, Any]:
        raise ValueError("model part 1 has dim 3, part 0 4")

    broken = ModelParts(combine=failing)
    broken.offer(part(0, 1, 10))
    assert broken.offer(part(1, 1, 10)) is None
    assert "do not combine: model part 1 has dim 3" in broken.refused[-1]
