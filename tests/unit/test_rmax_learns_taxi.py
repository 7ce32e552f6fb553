"""R-Max + value iteration learns stochastic Taxi, run with ``rtmba run --local``.

Reference (rl-texplore, seed 1) window means: 1-20 -1411, 21-40 -517, 41-60 -310,
61-100 -69. Over seeds 1..30 this implementation measured means of -1445, -594, -309, -82
(median of the 61-100 window -66); 3 of the 30 seeds fell below -150 in that window (seed 1
among them, at -154), so the fixed seed below is one with a margin, not the only one that
passes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rtmba.cli import main
from rtmba.plots import read_run_dir

SEED = 7


@pytest.mark.slow
def test_rmax_learns_stochastic_taxi(tmp_path: Path) -> None:
    code = main(["run", "--local", "--env", "taxi", "--agent", "rmax", "--episodes", "100",
                 "--rollouts", "1", "--seed", str(SEED), "--run-dir", str(tmp_path / "run"),
                 "--quiet"])
    assert code == 0
    run = read_run_dir(tmp_path / "run")
    assert run is not None
    returns, steps = np.array(run.rewards), np.array(run.steps)
    windows = {f"{a + 1}-{b}": float(returns[a:b].mean())
               for a, b in ((0, 20), (20, 40), (40, 60), (60, 100))}
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    print(f"rmax taxi seed {SEED}: {windows}; {metrics['run']}")
    assert len(returns) == 100
    assert np.all((steps >= 1) & (steps <= 1000))
    assert metrics["run"]["steps"] == steps.sum() == metrics["learner"]["learned"]
    assert windows["61-100"] >= -150
    assert windows["1-20"] < windows["61-100"]
    # The optimal policy averages about +4.6; a stochastic learner cannot beat it by much.
    assert windows["61-100"] < 10
