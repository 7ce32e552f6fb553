"""The visit heat map: counts from a real experience log, a PNG and a CSV on disk."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from rtmba.heatmap import landmark_visits, main, visit_counts
from shared.experience_log import ExperienceLog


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


def test_landmark_visits_count_the_stations_tried(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    # Three visits on the station at (col 9, row 20), one on (3, 0), one on the goal.
    run = _run_dir(tmp_path, [(20, 9), (20, 9), (20, 9), (0, 3), (11, 24), (10, 10)])
    counts, info = visit_counts(run, "col", "row")
    marks = landmark_visits(counts, info, top=1)
    assert marks["fuel station"] == {"cells": 62, "cells_visited": 2, "visits": 4,
                                     "top": [[9, 20, 3]]}
    assert marks["goal"]["visits"] == 1 and marks["start"]["visits"] == 0
    assert marks["start"]["top"] == []
    assert main([str(run), "--out", str(tmp_path / "v.png")]) == 0
    saved = json.loads((tmp_path / "v.json").read_text())
    assert saved["visits"] == 6 and saved["cells_visited"] == 4
    assert saved["landmarks"]["fuel station"]["visits"] == 4
    assert "fuel station: 4 visits on 2 of 62 cells; busiest (col, row): (9, 20) 3, (3, 0) 1" \
        in capsys.readouterr().out
