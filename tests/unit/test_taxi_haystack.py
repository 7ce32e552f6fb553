"""benchmarks/taxi_haystack.py: every illegal Taxi action in its class, from real run files."""

from __future__ import annotations

import csv
import json

import pytest

from benchmarks.taxi_haystack import classify, load_steps, main
from rtmba.cli import main as rtmba_main
from services.env.taxi import PICKUP, PUTDOWN
from shared.experience_log import ExperienceLog

NORTH = 0
# Passenger at landmark 0 (4, 0), destination landmark 1 (0, 3).
STEPS = [
    ((2, 2, 0, 1), PUTDOWN, -10.0),  # no passenger aboard
    ((2, 2, 0, 1), PICKUP, -10.0),  # away from the passenger: the search
    ((2, 2, 0, 2), PICKUP, -10.0),  # same cell and passenger, another destination
    ((2, 2, 0, 2), PICKUP, -10.0),  # the same pair again: a repeat
    ((2, 2, 0, 2), NORTH, -1.0),
    ((4, 0, 0, 1), PICKUP, -1.0),  # found
    ((4, 0, 4, 1), PICKUP, -10.0),  # passenger aboard
    ((4, 0, 4, 1), PUTDOWN, -10.0),  # away from the destination
    ((0, 3, 4, 1), PUTDOWN, 20.0),  # delivered
]


def test_each_illegal_action_falls_in_its_class() -> None:
    report = classify(STEPS)
    assert report["classes"] == {"pickup_passenger_aboard": 1, "pickup_elsewhere": 1,
                                 "pickup_elsewhere_cell_tried": 2,
                                 "putdown_no_passenger": 1, "putdown_elsewhere": 1}
    assert report["illegal"] == 6 and report["repeats"] == 1
    assert report["deliveries"] == 1 and report["cumulative"] == sum(r for *_, r in STEPS)
    assert report["found"] == {"pickup_at_landmark_0": 5, "delivery_to_landmark_1": 8}
    assert report["all_found_by"] is None  # three landmarks of each kind still unknown


def test_a_local_run_and_a_hand_written_bus_log_read_alike(tmp_path) -> None:
    assert rtmba_main(["run", "--local", "--env", "taxi", "--agent", "texplore", "--steps",
                       "40", "--rollouts", "5", "--planner-opt", "max_depth=10", "--seed", "2",
                       "--run-dir", str(tmp_path / "local"), "--quiet"]) == 0
    steps = load_steps(tmp_path / "local")
    assert len(steps) == 40
    with (tmp_path / "local" / "episodes.csv").open() as fh:
        assert sum(float(row["reward"]) for row in csv.DictReader(fh)) == \
            sum(r for *_, r in steps)
    # The same steps as an actor's experience log written by hand.
    log = ExperienceLog(tmp_path / "bus" / "state" / "actor-0" / "experiences.log")
    for i, (s, a, r) in enumerate(steps):
        log.append({"seq": i, "episode": 0, "step": i, "s": list(s), "a": a, "r": r,
                    "s2": list(s), "terminal": False, "truncated": False,
                    "model_version": -1})
    log.close()
    assert load_steps(tmp_path / "bus") == steps
    assert classify(load_steps(tmp_path / "bus")) == classify(steps)


def test_the_command_prints_json_and_refuses_a_directory_without_steps(tmp_path, capsys
                                                                       ) -> None:
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "result.json").write_text(json.dumps({"rewards": [-1.0]}))
    assert main([str(tmp_path / "old")]) == 2
    assert "no states" in capsys.readouterr().err
    assert main([str(tmp_path / "empty")]) == 2
    assert "neither result.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--steps", "0"])
