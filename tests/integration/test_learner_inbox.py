"""The learner's inbox: experience batches held encoded and validated as they are taken,
at most about a thousand experiences an update (a real zenoh session on loopback)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from services.env.registry import make_env
from services.learner import service as learner_service
from services.learner.service import LearnerService
from shared.codec import encode
from shared.config import BusConfig, LearnerConfig
from shared.messages import Experience, ExperienceBatch
from shared.validation import experience_batch_check
from tests.integration.conftest import free_port

RUN = "inbox"


@pytest.fixture()
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture()
def learner(endpoint: str) -> Iterator[LearnerService]:
    bus = BusConfig(mode="peer", connect=[], listen=[endpoint])
    svc = LearnerService(LearnerConfig(agent="rmax"), "env0", RUN, bus, None)
    svc.spec = make_env("taxi", None, 0).spec
    svc._batch_check = experience_batch_check(svc.spec)
    try:
        yield svc
    finally:
        svc.rt.close()


def _batch(first: int, n: int) -> bytes:
    exps = [Experience(run=RUN, actor_id="actor0", seq=i, episode=0, step=i,
                       s=[0.0, 0.0, 0.0, 1.0], a=0, r=-1.0, s2=[1.0, 0.0, 0.0, 1.0],
                       terminal=False, obs_seq=i, env_id="env0")
            for i in range(first, first + n)]
    return encode(ExperienceBatch(run=RUN, source="actor0", experiences=exps).model_dump())


def test_a_backlog_is_taken_in_steps_and_a_bad_batch_is_dropped_alone(
        learner: LearnerService) -> None:
    key = "rtmba/inbox/experience/actor0"
    for b in range(30):
        learner._on_experiences(_batch(100 * b, 100), key)
    learner._on_experiences(b"\x92not a map", key)  # malformed, queued like the rest
    learner._on_experiences(_batch(3000, 5), key)
    learner._wake.clear()
    first = learner._collect()
    assert [seq for _, _, seq in first] == list(range(learner_service.TAKE_AT_MOST))
    assert len(learner._queue) == 20 + 2 and learner._wake.is_set()  # the rest, encoded
    later = [seq for _ in range(3) for _, _, seq in learner._collect()]
    assert later == list(range(1000, 3005))  # in order; the malformed batch alone lost
    assert learner.rt.metrics.get("rejected.malformed") == 1
    assert not learner._queue


def test_a_learner_far_behind_holds_little_and_reads_the_rest_back_in_order(
        learner: LearnerService, endpoint: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # The actor's side: its log of 5,000 experiences, answering range queries as the actor
    # does, on its own session connected to the learner's.
    from services.actor.service import RANGE_REPLY_LIMIT
    from shared.service import ServiceRuntime

    one_batch = len(_batch(0, 100))
    monkeypatch.setattr(learner_service, "INBOX_AT_MOST_BYTES", 3 * one_batch)
    monkeypatch.setattr(learner_service, "AHEAD_AT_MOST", 500)
    monkeypatch.setattr(learner_service, "GAP_RETRY_S", 0.0)
    actor_bus = BusConfig(mode="peer", connect=[endpoint], listen=[])
    actor = ServiceRuntime("actor", "actor0", RUN, actor_bus, None)
    try:
        log = [_batch_experiences(100 * b, 100) for b in range(50)]
        everything = [e for batch in log for e in batch]

        def answer_range(params: dict[str, str]) -> list[ExperienceBatch]:
            first, last = int(params["from"]), int(params["to"])
            last = min(last, first + RANGE_REPLY_LIMIT - 1)
            return [ExperienceBatch(run=RUN, source="actor0",
                                    experiences=everything[first:last + 1])]

        actor.bus.queryable(actor.bus.keys.experience_log("actor0"), answer_range)
        key = "rtmba/inbox/experience/actor0"
        learned: list[int] = []
        most_pending = most_queued = 0
        learner._on_experiences(_batch(0, 100), key)
        learned += [seq for _, _, seq in learner._collect()]  # the actor is known now
        for b in range(1, 50):  # the rest arrive while the learner is busy
            learner._on_experiences(_batch(100 * b, 100), key)
            most_queued = max(most_queued, learner._queued_bytes)
        for _ in range(200):
            learned += [seq for _, _, seq in learner._collect()]
            most_pending = max(most_pending, len(learner.pending["actor0"]))
            if len(learned) == 5000:
                break
        assert learned == list(range(5000))  # every experience once, in order
        assert most_queued <= 3 * one_batch
        assert most_pending <= 500 + RANGE_REPLY_LIMIT
        assert learner.rt.metrics.get("inbox_dropped") > 40
        assert not learner._behind and learner._queued_bytes == 0
    finally:
        actor.close()


def _batch_experiences(first: int, n: int) -> list[Experience]:
    return [Experience(run=RUN, actor_id="actor0", seq=i, episode=0, step=i,
                       s=[0.0, 0.0, 0.0, 1.0], a=0, r=-1.0, s2=[1.0, 0.0, 0.0, 1.0],
                       terminal=False, obs_seq=i, env_id="env0")
            for i in range(first, first + n)]

