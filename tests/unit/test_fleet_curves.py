"""benchmarks/fleet_curves.py: both curves compared window by window, from a CSV."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from benchmarks.fleet_curves import main

# Per seed, the reward of each window of 250 experiences: the fleet far below one actor in
# the first two windows (the same in every seed, so the t-test is sure), level after.
ONE = {1: [-700, -300, 0, 10], 2: [-720, -320, 5, 12], 3: [-690, -310, -3, 8]}
FOUR = {1: [-900, -500, 2, 9], 2: [-910, -520, 0, 14], 3: [-905, -515, -4, 7]}


def _write(path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["actors", "seed", "experiences", "window_reward", "cumulative_reward"])
        for n, by_seed in ((1, ONE), (4, FOUR)):
            for seed, windows in by_seed.items():
                total = 0.0
                for i, reward in enumerate(windows):
                    total += reward
                    w.writerow([n, seed, (i + 1) * 250, reward, total])


def test_the_fleet_is_level_from_the_window_after_its_last_significant_deficit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _write(tmp_path / "in.csv")
    monkeypatch.setattr(sys, "argv", ["fleet_curves.py", "--from-csv", str(tmp_path / "in.csv"),
                                      "--out", str(tmp_path / "out")])
    assert main() == 0
    out = json.loads(capsys.readouterr().out)
    assert out["window"] == 250 and out["steps"] == 1000 and out["seeds"] == [1, 2, 3]
    fleet = out["by_actors"]["4"]
    assert fleet["window_difference_vs_first"][:2] == [pytest.approx(-201.7, abs=0.1),
                                                       pytest.approx(-201.7, abs=0.1)]
    assert all(p < 0.01 for p in fleet["window_p_vs_first"][:2])
    assert all(p > 0.3 for p in fleet["window_p_vs_first"][2:])
    assert fleet["level_from"] == 500
    # The cumulative deficit stays: the fleet never makes up its first two windows.
    assert fleet["difference_vs_first"][-1] == pytest.approx(-404.7, abs=0.1)
    assert out["by_actors"]["1"]["window_reward"][0] == pytest.approx(-703.3, abs=0.1)
    assert "wall_s" not in fleet  # a CSV has no wall times
    assert (tmp_path / "out" / "fleet_curves.png").stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "out" / "fleet_curves.csv").open()))
    assert len(rows) == 24


def test_a_missing_csv_is_an_error_naming_it(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "argv", ["fleet_curves.py", "--from-csv",
                                      str(tmp_path / "none.csv"), "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code == 2
