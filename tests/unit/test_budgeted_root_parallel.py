"""A budgeted actor with root-parallel planners: one planner gone makes one step wait out
the budget's timeout, not every step."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from services.actor.experience_sender import ExperienceSender
from services.actor.loop import ActorLoop
from shared.config import ActorConfig
from shared.experience_log import ExperienceLog
from shared.messages import Action, Observation, Policy
from shared.metrics import Metrics

STATE = [1.0, 2.0]  # an env whose every step stays in one state


def observation(seq: int, last_action: int | None) -> Observation:
    return Observation(run="r", env_id="env0", seq=seq, episode=0, step=seq - 1, state=STATE,
                       reward=-1.0, last_action=last_action)


def search(planner: str, root_seq: int, rollouts: int, experience_seq: int) -> Policy:
    return Policy(run="r", planner_id=planner, version=root_seq, model_version=1,
                  experience_seq=experience_seq, root_seq=root_seq, root_env="env0",
                  rollouts=rollouts, states=np.array([STATE]), q=np.array([[1.0, 0.0]]))


def _wait_for(actions: list[Action], n: int, within_s: float) -> float:
    started = time.monotonic()
    while len(actions) < n and time.monotonic() - started < within_s:
        time.sleep(0.02)
    return time.monotonic() - started


@contextmanager
def _budgeted_loop(tmp_path: Path, budget_timeout_s: float
                   ) -> Iterator[tuple[ActorLoop, Metrics, list[Action]]]:
    """A budgeted actor (8 rollouts a step) running on its own thread, and what it acts."""
    metrics, stop, actions = Metrics(), threading.Event(), []
    cfg = ActorConfig(rate_hz=10.0, rollouts=8, budget_timeout_s=budget_timeout_s)
    loop = ActorLoop(cfg, "r", 2, ExperienceLog(tmp_path / "log"), metrics,
                     publish_action=actions.append,
                     send_experience=ExperienceSender(lambda batch: None, 0.0), stop=stop)
    thread = threading.Thread(target=loop.run_budgeted, daemon=True)
    thread.start()
    try:
        yield loop, metrics, actions
    finally:
        stop.set()
        thread.join(5.0)


def test_a_planner_silent_past_the_timeout_is_taken_as_gone(tmp_path: Path) -> None:
    with _budgeted_loop(tmp_path, budget_timeout_s=1.0) as (loop, metrics, actions):
        # Both planners search root 1, 4 rollouts each: the budget of 8 is met at once.
        loop.on_observation(observation(1, None))
        loop.on_policy(search("p0", 1, 4, -1))
        loop.on_policy(search("p1", 1, 4, -1))
        _wait_for(actions, 1, 5.0)
        assert len(actions) == 1 and metrics.get("budget_timeouts") == 0
        # Root 2: p0 reports its share, p1 is never heard again: the step waits out the
        # timeout (or p1's silence, as long), then acts on p0's share.
        loop.on_observation(observation(2, actions[0].action))
        loop.on_policy(search("p0", 2, 4, 0))
        _wait_for(actions, 2, 5.0)
        assert len(actions) == 2
        late = metrics.get("budget_timeouts") + metrics.get("budget_of_planners_heard")
        assert late == 1
        # Roots 3 and 4: p1 long silent, so p0's share is the budget from the start; short
        # of it, the actor waits.
        for seq in (3, 4):
            loop.on_observation(observation(seq, actions[-1].action))
            loop.on_policy(search("p0", seq, 3, seq - 2))
            time.sleep(0.3)
            assert len(actions) == seq - 1
            loop.on_policy(search("p0", seq, 4, seq - 2))
            _wait_for(actions, seq, 5.0)
            assert len(actions) == seq
        assert metrics.get("budget_timeouts") + metrics.get("budget_of_planners_heard") == 3
        assert metrics.get("budget_of_planners_heard") >= 2


def test_a_planner_back_within_the_timeout_is_waited_for(tmp_path: Path) -> None:
    with _budgeted_loop(tmp_path, budget_timeout_s=60.0) as (loop, metrics, actions):
        loop.on_observation(observation(1, None))
        loop.on_policy(search("p0", 1, 4, -1))
        loop.on_policy(search("p1", 0, 4, -1))  # p1 heard, still on an older root
        time.sleep(1.0)  # as a restarted planner warming up
        assert actions == []  # half the budget and p1 not gone: wait
        loop.on_policy(search("p1", 1, 4, -1))
        _wait_for(actions, 1, 5.0)
        assert len(actions) == 1
        assert metrics.get("budget_of_planners_heard") == 0
        assert metrics.get("budget_timeouts") == 0
