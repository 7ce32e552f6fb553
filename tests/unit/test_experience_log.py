from __future__ import annotations

from pathlib import Path

from shared.experience_log import ExperienceLog, read_log


def rec(i: int) -> dict:
    return {"seq": i, "episode": 0, "step": i, "s": [float(i)], "a": i % 3, "r": -1.0,
            "s2": [float(i + 1)], "terminal": False, "truncated": False}


def test_range_from_memory_and_from_disk(tmp_path: Path) -> None:
    log = ExperienceLog(tmp_path / "x.log", memory=100)
    for i in range(250):
        log.append(rec(i))
    assert log.next_seq == 250
    assert [r["seq"] for r in log.range(240, 245)] == list(range(240, 246))
    old = log.range(3, 7)  # no longer in memory: read back from the file
    assert [r["seq"] for r in old] == [3, 4, 5, 6, 7]
    assert old[0]["s"] == [3.0]
    assert log.range(248, 10**9) == [rec(248), rec(249)]
    assert log.range(300, 400) == []
    log.close()


def torn_log(path: Path, n: int) -> Path:
    """A log of ``n`` records and then one cut short by a crash."""
    log = ExperienceLog(path)
    for i in range(n):
        log.append(rec(i))
    log.close()
    with path.open("ab") as fh:
        fh.write(b"\x40\x00\x00\x00partial")
    return path


def test_reopen_continues_and_drops_a_torn_tail(tmp_path: Path) -> None:
    path = torn_log(tmp_path / "x.log", 10)
    again = ExperienceLog(path)
    assert again.next_seq == 10
    again.append(rec(10))
    assert [r["seq"] for r in again.range(0, 10)] == list(range(11))
    again.close()


def test_read_log_reads_a_finished_run_without_touching_it(tmp_path: Path) -> None:
    path = torn_log(tmp_path / "x.log", 5)
    size = path.stat().st_size
    assert [r["seq"] for r in read_log(path)] == [0, 1, 2, 3, 4]
    assert path.stat().st_size == size  # the torn tail is left where it is
    assert read_log(tmp_path / "absent.log") == []
