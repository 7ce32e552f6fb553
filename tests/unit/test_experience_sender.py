"""The actor's experience rate limiter: nothing delayed at low rates, batched at high."""

from __future__ import annotations

import threading
import time

from services.actor.experience_sender import ExperienceSender


def test_without_an_interval_every_experience_goes_alone() -> None:
    sent: list[list[dict]] = []
    sender = ExperienceSender(sent.append, 0.0)
    for i in range(5):
        sender.add({"seq": i})
    assert sent == [[{"seq": i}] for i in range(5)]


def test_within_the_interval_experiences_wait_for_a_poll_and_leave_together() -> None:
    sent: list[list[dict]] = []
    sender = ExperienceSender(sent.append, 0.05)
    sender.add({"seq": 0})  # the first leaves at once
    for i in range(1, 4):
        sender.add({"seq": i})
    assert [len(b) for b in sent] == [1]
    sender.poll()  # too early: still held
    assert sender.pending == 3
    time.sleep(0.06)
    sender.poll()
    assert [[r["seq"] for r in b] for b in sent] == [[0], [1, 2, 3]]
    assert sender.pending == 0


def test_an_experience_after_a_quiet_interval_is_not_delayed() -> None:
    sent: list[list[dict]] = []
    sender = ExperienceSender(sent.append, 0.02)
    sender.add({"seq": 0})
    time.sleep(0.03)
    sender.add({"seq": 1})  # 10 Hz-like spacing: straight out
    assert [len(b) for b in sent] == [1, 1]


def test_a_full_batch_leaves_without_waiting() -> None:
    sent: list[list[dict]] = []
    sender = ExperienceSender(sent.append, 10.0, max_batch=4)
    for i in range(9):
        sender.add({"seq": i})
    assert [len(b) for b in sent] == [1, 4, 4]


def test_flush_sends_the_rest_and_concurrent_adds_stay_in_order() -> None:
    sent: list[list[dict]] = []
    sender = ExperienceSender(sent.append, 0.001)
    seq = iter(range(10_000))
    lock = threading.Lock()

    def producer() -> None:
        for _ in range(2_500):
            with lock:  # the actor assigns seqs in order, then adds (io lock)
                sender.add({"seq": next(seq)})

    threads = [threading.Thread(target=producer) for _ in range(4)]
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        sender.poll()
    for t in threads:
        t.join()
    sender.flush()
    flat = [r["seq"] for b in sent for r in b]
    assert flat == list(range(10_000))
