"""The visit heat map: counts from a real experience log, a PNG and a CSV on disk."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from rtmba.heatmap import main, visit_counts
from services.actor.experience_log import ExperienceLog


def _run_dir(tmp_path: Path, cells: list[tuple[int, int]]) -> Path:
    run = tmp_path / "run"
    (run / "state" / "actor-actor0").mkdir(parents=True)
    (run / "config.toml").write_text('[env]\nname = "fuelworld"\n')
    log = ExperienceLog(run / "state" / "actor-actor0" / "experiences.log")
    for seq, (row, col) in enumerate(cells):
        log.append({"seq": seq, "episode": 0, "step": seq, "s": [row, col, 15.0], "a": 0,
                    "r": -1.0, "s2": [row, col, 14.0], "terminal": False, "truncated": False,
                    "model_version": -1})
    log.close()
    return run


def test_counts_every_logged_state_in_its_cell(tmp_path: Path) -> None:
    run = _run_dir(tmp_path, [(7, 0), (7, 0), (8, 1), (20, 30)])
    counts, info = visit_counts(run, "col", "row")
    assert counts.shape == (21, 31)
    assert counts[7, 0] == 2 and counts[8, 1] == 1 and counts[20, 30] == 1
    assert counts.sum() == 4
    assert (24, 11) in info["landmarks"]["goal"]
    first_two, _ = visit_counts(run, "col", "row", steps=2)
    assert first_two.sum() == 2


def test_writes_a_png_and_csv_and_refuses_bad_features(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    run = _run_dir(tmp_path, [(7, 0), (9, 3)])
    out = tmp_path / "map.png"
    assert main([str(run), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(out.with_suffix(".csv").open()))
    assert {(r["row"], r["col"], r["visits"]) for r in rows} == {("7", "0", "1"),
                                                                  ("9", "3", "1")}
    assert main([str(run), "--x", "speed"]) == 2
    assert "'speed' is not a feature of fuelworld" in capsys.readouterr().err
    assert main([str(tmp_path / "nowhere")]) == 2
