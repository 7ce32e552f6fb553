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
def learner() -> Iterator[LearnerService]:
    bus = BusConfig(mode="peer", connect=[], listen=[f"tcp/127.0.0.1:{free_port()}"])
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
