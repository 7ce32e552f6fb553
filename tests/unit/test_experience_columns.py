"""The TEXPLORE model's compact experience store, and the actor's encoded log window."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from services.learner.texplore.experience_columns import ExperienceColumns
from shared.experience_log import ExperienceLog


def test_columns_keep_every_row_in_order_past_their_capacity() -> None:
    cols = ExperienceColumns(dim=2, history=1, capacity=2)
    for i in range(5):
        cols.append(np.array([i, -i]), i % 3, 0.5 * i, np.array([i + 1, 0]), i == 4,
                    np.array([i - 1]))
    assert len(cols) == 5
    np.testing.assert_array_equal(cols["s"], [[i, -i] for i in range(5)])
    assert cols["a"].tolist() == [0, 1, 2, 0, 1]
    assert cols["r"].tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    np.testing.assert_array_equal(cols["s2"][:, 0], [1, 2, 3, 4, 5])
    assert cols["terminal"].tolist() == [False, False, False, False, True]
    assert cols["h"].tolist() == [[-1], [0], [1], [2], [3]]


def test_columns_without_history_have_empty_rows() -> None:
    cols = ExperienceColumns(dim=1, history=0)
    cols.append(np.array([1.0]), 0, 0.0, np.array([2.0]), False, np.zeros(0, np.int64))
    assert cols["h"].shape == (1, 0)


def test_the_log_answers_from_memory_and_from_its_file_alike(tmp_path: Path) -> None:
    log = ExperienceLog(tmp_path / "x.log", memory=100)
    records = [{"seq": i, "s": [float(i), 1.0], "a": i % 4} for i in range(250)]
    for record in records:
        log.append(record)
    assert log.range(200, 249) == records[200:]  # the newest, from memory
    assert log.range(0, 249) == records  # most of them read back from the file
    log.close()
    again = ExperienceLog(tmp_path / "x.log", memory=100)
    assert again.next_seq == 250 and again.range(240, 260) == records[240:]
