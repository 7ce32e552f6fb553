"""The actor's table of action values: merging, replacing, lookup by exact state."""

from __future__ import annotations

import time

import numpy as np

from services.actor.policy_table import PolicyTable
from shared.messages import Policy


def policy(states: list[list[float]], q: list[list[float]], *, version: int = 1,
           full: bool = False, model_version: int = 3) -> Policy:
    return Policy(run="r", planner_id="p", version=version, model_version=model_version,
                  experience_seq=7, root_seq=11, rollouts=40, complete=False, full=full,
                  states=np.array(states, dtype=np.float64).reshape(len(states), -1),
                  q=np.array(q, dtype=np.float64).reshape(len(q), -1), t=time.time())


def test_rows_carry_their_message_and_values() -> None:
    table = PolicyTable()
    table.merge(policy([[0, 1], [2, 3]], [[1, 2, 3], [4, 5, 6]], version=5))
    row = table.lookup(np.array([2.0, 3.0]))
    assert row is not None
    assert row.q.tolist() == [4, 5, 6]
    assert (row.model_version, row.policy_version, row.experience_seq, row.root_seq,
            row.rollouts, row.complete) == (3, 5, 7, 11, 40, False)
    assert table.lookup([0.0, 1.0]).q.tolist() == [1, 2, 3]
    assert table.lookup([1.0, 1.0]) is None
    assert table.newest_version == 5


def test_partial_merges_and_full_replaces() -> None:
    table = PolicyTable()
    table.merge(policy([[0, 0], [1, 1]], [[1, 1], [2, 2]], version=1))
    table.merge(policy([[1, 1], [2, 2]], [[9, 9], [3, 3]], version=2))
    assert table.lookup([0, 0]).q.tolist() == [1, 1]  # kept
    assert table.lookup([1, 1]).q.tolist() == [9, 9]  # newer row wins
    assert table.lookup([1, 1]).policy_version == 2
    table.merge(policy([[5, 5]], [[0, 1]], version=3, full=True))
    assert len(table.rows) == 1
    assert table.lookup([0, 0]) is None and table.lookup([5, 5]) is not None


def test_negative_zero_is_the_same_state() -> None:
    table = PolicyTable()
    table.merge(policy([[-0.0, 2.0]], [[1.0, 0.0]]))
    assert table.lookup([0.0, 2.0]) is not None


def test_empty_message_changes_nothing_but_the_version() -> None:
    table = PolicyTable()
    table.merge(policy([[1, 2]], [[1, 0]], version=1))
    table.merge(Policy(run="r", planner_id="p", version=2, model_version=3, experience_seq=7,
                       root_seq=11, rollouts=0, complete=False, full=False,
                       states=np.zeros((0, 2)), q=np.zeros((0, 2)), t=time.time()))
    assert table.lookup([1, 2]) is not None and table.newest_version == 2


def test_a_table_over_its_cap_starts_again_from_the_message() -> None:
    table = PolicyTable(max_rows=3)
    table.merge(policy([[0], [1], [2]], [[0, 0]] * 3))
    table.merge(policy([[3], [4]], [[1, 1]] * 2, version=2))
    assert sorted(np.frombuffer(k)[0] for k in table.rows) == [3.0, 4.0]


def test_a_late_reply_never_wipes_newer_live_rows() -> None:
    """The late joiner's query for the newest policies is answered on another path than
    the live messages: an older, empty full table arriving after a newer live row must
    not leave the actor with nothing to act on."""
    table = PolicyTable()
    table.merge(policy([[1, 2]], [[0, 5]], version=2))  # live: the root's row
    empty = Policy(run="r", planner_id="p", version=1, full=True, states=np.zeros((0, 2)),
                   q=np.zeros((0, 2)))
    table.merge(empty, backfill=True)  # the reply, late
    row = table.lookup([1, 2])
    assert row is not None and row.policy_version == 2
    assert table.stale_replies == 1 and table.newest_version == 2
    # A stale reply still fills states the table lacks, and never overwrites a row.
    table.merge(policy([[1, 2], [3, 4]], [[9, 9], [7, 7]], version=2), backfill=True)
    assert table.lookup([1, 2]).q.tolist() == [0, 5]
    assert table.lookup([3, 4]).q.tolist() == [7, 7]


def test_a_reply_newer_than_anything_live_merges_as_usual() -> None:
    table = PolicyTable()
    table.merge(policy([[1, 2]], [[0, 5]], version=1))
    table.merge(policy([[3, 4]], [[1, 1]], version=4, full=True), backfill=True)
    assert table.lookup([1, 2]) is None and table.lookup([3, 4]) is not None
    assert table.stale_replies == 0


def test_a_restarted_planner_counting_from_one_is_heard() -> None:
    table = PolicyTable()
    table.merge(policy([[1, 2]], [[0, 5]], version=900))
    table.merge(policy([[1, 2]], [[8, 8]], version=1))  # live, after a planner restart
    assert table.lookup([1, 2]).q.tolist() == [8, 8]


def search(planner: str, q: list[float], rollouts: int, root_seq: int, *,
           root_env: str = "env0", version: int = 1) -> Policy:
    return Policy(run="r", planner_id=planner, version=version, model_version=3,
                  experience_seq=7, root_seq=root_seq, root_env=root_env, rollouts=rollouts,
                  states=np.array([[1.0, 2.0]]), q=np.array([q]), t=time.time())


def test_one_planner_alone_replaces_its_rows() -> None:
    table = PolicyTable()
    table.merge(search("p0", [1.0, 0.0], 10, root_seq=5))
    table.merge(search("p0", [3.0, 0.0], 20, root_seq=5, version=2))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [3.0, 0.0] and row.rollouts == 20


def test_planners_searching_one_root_are_combined_by_their_rollouts() -> None:
    table = PolicyTable()
    table.merge(search("p0", [1.0, 0.0], 10, root_seq=5))
    table.merge(search("p1", [4.0, 3.0], 30, root_seq=5))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [3.25, 2.25] and row.rollouts == 40
    # p0's newer message of the same search replaces its own part only.
    table.merge(search("p0", [2.0, 2.0], 30, root_seq=5, version=2))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [3.0, 2.5] and row.rollouts == 60


def test_a_newer_root_starts_over_and_a_late_older_search_is_ignored() -> None:
    table = PolicyTable()
    table.merge(search("p0", [1.0, 0.0], 10, root_seq=5))
    table.merge(search("p1", [4.0, 3.0], 10, root_seq=5))
    table.merge(search("p0", [0.0, 9.0], 10, root_seq=6, version=2))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [0.0, 9.0] and (row.root_seq, row.rollouts) == (6, 10)
    table.merge(search("p1", [7.0, 7.0], 10, root_seq=5, version=2))  # late, older root
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [0.0, 9.0] and row.root_seq == 6
    table.merge(search("p1", [2.0, 1.0], 30, root_seq=6, version=3))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [1.5, 3.0] and row.rollouts == 40


def test_roots_of_different_envs_are_different_searches() -> None:
    table = PolicyTable()
    table.merge(search("p0", [1.0, 0.0], 10, root_seq=5, root_env="env0"))
    table.merge(search("p1", [5.0, 0.0], 10, root_seq=5, root_env="env1"))
    row = table.lookup([1.0, 2.0])
    assert row.q.tolist() == [5.0, 0.0] and row.root_env == "env1" and row.rollouts == 10


def test_rows_say_what_each_actor_s_experience_they_were_planned_on() -> None:
    table = PolicyTable()
    msg = search("p0", [1.0, 0.0], 10, root_seq=5)
    msg.experience_seqs = {"actor0": 12, "actor1": 4}
    table.merge(msg)
    origin = table.lookup([1.0, 2.0]).origin
    assert origin.learned_from("actor0") == 12 and origin.learned_from("actor1") == 4
    assert origin.learned_from("actor2") == -1
    table.merge(search("p0", [1.0, 0.0], 10, root_seq=6, version=2))
    assert table.lookup([1.0, 2.0]).origin.learned_from("anyone") == 7  # no map: the scalar
