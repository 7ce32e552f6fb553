"""What the planners put on the bus in real time: few messages, nothing the actor lacks."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from services.agents import make_learner, make_planner
from services.env.taxi import Taxi
from services.learner.rmax import RMaxModel
from shared.config import LearnerConfig, PlannerConfig
from shared.transition import Transition

SPEC = Taxi().spec
ROOT = np.array([2.0, 2.0, 0.0, 1.0])


def _uct(options: dict) -> Any:
    agent = make_learner(SPEC, LearnerConfig(agent="texplore"))
    core = make_planner(SPEC, PlannerConfig(algorithm="uct", options=options))
    core.load_model(agent.snapshot())
    return core


def test_uct_holds_rows_between_messages_and_sends_them_together() -> None:
    core = _uct({"publish_s": 0.2, "slice_s": 0.005})
    first = core.step(ROOT, True, True, 0.01)  # nothing sent yet: goes out at once
    assert first is not None and any((s == ROOT).all() for s in first.states)
    other = np.array([3.0, 2.0, 0.0, 1.0])
    held = [core.step(ROOT, False, False, 0.01), core.step(other, True, False, 0.01)]
    assert held == [None, None]  # within publish_s: held back
    time.sleep(0.2)
    rows = core.step(other, False, False, 0.01)
    assert rows is not None
    keys = {s.tobytes() for s in rows.states}
    assert ROOT.tobytes() in keys and other.tobytes() in keys  # both roots' rows, once each
    assert len(keys) == len(rows.states) and rows.q.shape == (len(keys), SPEC.num_actions)


def test_uct_publishes_every_slice_at_low_rates_and_throttles_at_high() -> None:
    core = _uct({"slice_s": 0.002})
    sent = sum(core.step(ROOT, False, False, 0.1) is not None for _ in range(10))
    assert sent == 10  # 10 Hz period: every slice
    core = _uct({"slice_s": 0.002})
    started = time.perf_counter()
    sent = sum(core.step(ROOT, False, False, 0.01) is not None for _ in range(20))
    elapsed = time.perf_counter() - started
    assert sent <= 1 + elapsed / 0.03 + 1e-9  # 100 Hz period: at most one per 30 ms
    assert sent < 20


def test_value_iteration_sends_a_root_row_only_for_a_state_it_does_not_know() -> None:
    model = RMaxModel(SPEC, known_count=1)
    s = np.array([0.0, 0.0, 0.0, 1.0])
    for a in range(6):
        model.add(Transition(s, a, -1.0, np.array([1.0, 0.0, 0.0, 1.0]), False))
    core = make_planner(SPEC, PlannerConfig(algorithm="value_iteration"))
    core.load_model(model.snapshot().to_dict())
    table = core.step(s, True, True, 0.01)
    assert table is not None and table.full
    assert core.step(s, True, False, 0.01) is None  # known: the table already has it
    progress = core.step(s, False, True, 0.01)  # the learner's progress: say it is current
    assert progress is not None and not progress.full and (progress.states == s).all()
    unknown = np.array([4.0, 4.0, 0.0, 1.0])
    row = core.step(unknown, True, False, 0.01)
    assert row is not None and not row.full and (row.states == unknown).all()
    assert np.all(row.q == core.qmax)


def test_value_iteration_budgeted_resends_a_known_root_after_progress() -> None:
    """Budgeted: the learner's progress can reach the planner before the observation that
    made the experience; the row then announcing it is the old root's, so the new root,
    though the full table has it, needs a row saying it is current."""
    model = RMaxModel(SPEC, known_count=1)
    s, s2 = np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 1.0])
    for a in range(6):
        model.add(Transition(s, a, -1.0, s2, False))
    for budgeted, resent in ((True, True), (False, False)):
        core = make_planner(SPEC, PlannerConfig(algorithm="value_iteration"),
                                  budget_rollouts=1 if budgeted else None)
        core.load_model(model.snapshot().to_dict())
        assert core.step(s, True, True, 0.01).full
        assert core.step(s2, True, False, 0.01) is None  # known, table current
        assert core.step(s2, False, True, 0.01) is not None  # progress on the old root
        row = core.step(s, True, False, 0.01)  # the new root arrives late
        assert (row is not None) == resent
        if resent:
            assert (row.states == s).all() and not row.full
