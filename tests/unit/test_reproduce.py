"""rtmba reproduce: the figure registry, the claims' verdicts and p-values on hand-made
results, the figure, claims.md/claims.json, the time left, and the command's errors."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from rtmba.claims import ResultRow, none_ahead, read_rows
from rtmba.cli import main as rtmba_main
from rtmba.experiment import REPO
from rtmba.figures import FIGURES
from rtmba.reproduce import DONE_LINE, Matrix, TimeLeft, report
from rtmba.reproduce_plot import draw_figure

FIGURE = FIGURES["gp-rmax"]
NONE = "gp-rmax:exploration=none"
GP = "gp-rmax:exploration=gp"

# Per env and agent, each seed's mean steps over episodes 11-20 (two seeds each).
WINDOW_MEANS = {
    ("mountaincar", "gp-rmax"): (200, 300),
    ("mountaincar", GP): (200, 300),
    ("mountaincar", NONE): (700, 800),
    ("mountaincar", "sarsa"): (700, 800),
    ("pendulum", "gp-rmax"): (900, 1000),
    ("pendulum", GP): (900, 1000),
    ("pendulum", "sarsa"): (100, 200),
    ("acrobot", "gp-rmax"): (300, 400),
    ("acrobot", GP): (300, 400),
    ("acrobot", "sarsa"): (500, 600),
}


def write_results(path: Path, episodes: int = 20, skip_env: str | None = None) -> Path:
    """Episodes 1-10 at the cap (so only the window counts), then the seed's mean +- 50
    in turn (the mean exactly), in the experiment's results.csv columns."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["agent", "env", "seed", "episode", "reward", "steps", "wall_s", "variant",
                    "mode"])
        for (env, agent), means in WINDOW_MEANS.items():
            if env == skip_env:
                continue
            for seed, mean in enumerate(means, start=1):
                for ep in range(1, episodes + 1):
                    steps = 1000 if ep <= 10 else mean + (50 if ep % 2 else -50)
                    w.writerow([agent, env, seed, ep, -steps, steps, 0.5, "", "K 1"])
    return path


def welch_p_df2(t: float) -> float:
    """Two-sided p of Student's t with 2 degrees of freedom (Welch's df for two pairs of
    equal spread): 1 - |t| / sqrt(t^2 + 2)."""
    return 1 - abs(t) / math.sqrt(t * t + 2)


def test_list_names_the_figure(capsys: pytest.CaptureFixture[str]) -> None:
    assert rtmba_main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("gp-rmax: ")
    assert "claim: GP-RMAX with exploration on Mountain Car averages under 300" in out


def test_a_bad_figure_name_names_the_figures(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        rtmba_main(["reproduce", "gp-rmx"])
    assert exc.value.code == 2
    assert "no figure 'gp-rmx'; the figures: gp-rmax" in capsys.readouterr().err


def test_an_env_outside_the_figure_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        rtmba_main(["reproduce", "gp-rmax", "--envs", "taxi"])
    assert "--envs: taxi not in the figure's mountaincar, pendulum" in capsys.readouterr().err


def test_the_gp_rmax_entry() -> None:
    assert FIGURE.agents == ("gp-rmax", GP, NONE, "gp-rmax:exploration=grid", "sarsa",
                             "texplore")
    assert FIGURE.rollouts == "1,texplore=100"
    assert FIGURE.envs == ("mountaincar", "pendulum", "acrobot", "bicycle")
    assert [FIGURE.domain(e).better for e in FIGURE.envs] == ["lower", "higher", "lower",
                                                              "higher"]
    assert (FIGURE.seeds, FIGURE.episodes, FIGURE.max_steps) == (5, 20, 1000)
    assert "3000" in FIGURE.notes


def test_claims_on_hand_made_results(tmp_path: Path) -> None:
    rows = read_rows(write_results(tmp_path / "results.csv"))
    below, ahead_of_sarsa, exploration, defaults_ahead, over_texplore = (
        c.check(rows) for c in FIGURE.claims)
    # (1) per-seed means 200 and 300: 250 < 300
    assert below.reproduced is True
    assert below.stats["mountaincar.mean"] == 250
    assert "250.0" in below.measured and "mean 250.0 < 300" in below.why
    # (3) 250 against 750, each pair 100 apart: t = -500 / sqrt(5000 / 2 * 2)
    p3 = welch_p_df2(-500 / math.sqrt(5000))
    assert p3 == pytest.approx(0.019419, abs=1e-6)
    assert exploration.reproduced is True
    assert exploration.stats["mountaincar.p"] == pytest.approx(p3, rel=1e-9)
    # (2) ahead on mountaincar (as (3)) and the pendulum (950 against 150, more is
    # better), not on the acrobot (350 against 550: fewer, but p 0.106); bicycle not run
    p_pendulum = welch_p_df2(800 / math.sqrt(5000))
    p_acrobot = welch_p_df2(-200 / math.sqrt(5000))
    assert p_pendulum == pytest.approx(0.007722, abs=1e-6)
    assert p_acrobot == pytest.approx(0.105573, abs=1e-6)
    assert ahead_of_sarsa.stats["mountaincar.p"] == pytest.approx(p3, rel=1e-9)
    assert ahead_of_sarsa.stats["pendulum.p"] == pytest.approx(p_pendulum, rel=1e-9)
    assert ahead_of_sarsa.stats["acrobot.p"] == pytest.approx(p_acrobot, rel=1e-9)
    assert ahead_of_sarsa.reproduced is False
    assert "acrobot: lower mean but p = 0.106, not < 0.05" in ahead_of_sarsa.why
    assert "bicycle not run" in ahead_of_sarsa.why
    # (4) the defaults' runs are the same numbers here; (5) TEXPLORE was not run
    assert defaults_ahead.reproduced is False
    assert defaults_ahead.stats["pendulum.p"] == pytest.approx(p_pendulum, rel=1e-9)
    assert over_texplore.reproduced is None and "texplore not run" in over_texplore.why


def test_a_claim_on_an_env_not_run_is_not_checked(tmp_path: Path) -> None:
    rows = read_rows(write_results(tmp_path / "results.csv", skip_env="acrobot"))
    verdict = FIGURE.claims[1].check(rows)
    # every run domain is ahead, but two were not run: neither reproduced nor refuted
    assert verdict.reproduced is None
    assert verdict.label == "not checked"
    assert verdict.why.startswith("acrobot not run; bicycle not run; mountaincar: lower mean")


def test_too_few_episodes_are_not_checked(tmp_path: Path) -> None:
    rows = read_rows(write_results(tmp_path / "results.csv", episodes=2))
    for claim in FIGURE.claims[:4]:  # the fifth needs TEXPLORE, not in these results
        verdict = claim.check(rows)
        assert verdict.reproduced is None
        assert "has 2 episodes, the claim needs episodes 11-20" in verdict.why


def test_the_figure_is_drawn(tmp_path: Path) -> None:
    rows = read_rows(write_results(tmp_path / "results.csv"))
    png = draw_figure(FIGURE, rows, tmp_path / "out" / "gp-rmax.png", FIGURE.max_steps)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no results"):
        draw_figure(FIGURE, [], tmp_path / "none.png")


def test_report_writes_the_claims_table(tmp_path: Path) -> None:
    write_results(tmp_path / "runs" / "results.csv")
    matrix = Matrix(FIGURE, FIGURE.agents, ("mountaincar", "pendulum", "acrobot"), 2, 20, 1)
    with (tmp_path / "stdout.txt").open("w") as out:
        assert report(matrix, tmp_path, out) == 0
    md = (tmp_path / "claims.md").read_text()
    assert "Envs not run (`--envs`): bicycle" in md
    assert "| GP-RMAX with exploration on Mountain Car averages under 300 steps per episode " \
           "over episodes 11-20 |" in md
    assert md.count("| reproduced |") == 2 and md.count("| not reproduced |") == 2
    assert "![gp-rmax](gp-rmax.png)" in md
    claims = json.loads((tmp_path / "claims.json").read_text())
    assert [c["reproduced"] for c in claims["claims"]] == [True, False, True, False, None]
    assert claims["runs"]["envs_not_run"] == ["bicycle"]
    assert (tmp_path / "gp-rmax.png").exists()


def test_report_without_results_fails(tmp_path: Path) -> None:
    matrix = Matrix(FIGURE, FIGURE.agents, FIGURE.envs, 1, 2, 1)
    assert report(matrix, tmp_path) == 1


def test_time_left_from_the_runs_done() -> None:
    cells = [(e, a, s) for e in ("mountaincar", "pendulum") for a in ("gp-rmax", "sarsa")
             for s in (1, 2)]
    clock = TimeLeft(cells, [("pendulum", "sarsa", 1)], jobs=2)
    assert clock.estimate() is None
    assert clock.line() == "reproduce: 1/8 runs done"
    for line in ("mountaincar/gp-rmax/seed1: done (20 episodes, 100.0 s)",
                 "mountaincar/sarsa/seed1: done (20 episodes, 10.0 s)"):
        m = DONE_LINE.match(line)
        assert m is not None
        clock.finished((m["env"], m["agent"], int(m["seed"])), float(m["secs"]))
    # left: gp-rmax 3 x 100 s (mountaincar's runs stand for the pendulum's), sarsa
    # 2 x 10 s, two at once
    assert clock.estimate() == pytest.approx(160.0)
    assert clock.line() == "reproduce: 3/8 runs done; about 3 min left"


def test_a_variant_s_done_line_is_read() -> None:
    m = DONE_LINE.match("acrobot/gp-rmax:exploration=none/seed3: done (20 episodes, 812.4 s)")
    assert m is not None
    assert (m["env"], m["agent"], m["seed"], m["secs"]) == ("acrobot", NONE, "3", "812.4")


@pytest.mark.slow
def test_reproduce_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "gp"
    cmd = [sys.executable, "-m", "rtmba", "reproduce", "gp-rmax", "--envs", "mountaincar",
           "--agents", "gp-rmax,sarsa", "--seeds", "1", "--episodes", "2", "--jobs", "1",
           "--out", str(out)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "reproduce: 0/2 runs done" in done.stdout
    assert "reproduce: 2/2 runs done" in done.stdout
    assert (out / "gp-rmax.png").exists()
    assert {r.agent for r in read_rows(out / "runs" / "results.csv")} == {"gp-rmax", "sarsa"}
    claims = json.loads((out / "claims.json").read_text())
    # two episodes reach no claim's window (nor were all agents run): none is checked
    assert [c["verdict"] for c in claims["claims"]] == ["not checked"] * 5
    md = (out / "claims.md").read_text()
    assert "Envs not run (`--envs`): pendulum, acrobot, bicycle" in md
    assert "Agents not run (`--agents`): gp-rmax:exploration=gp, gp-rmax:exploration=none, " \
           "gp-rmax:exploration=grid, texplore" in md
    # a second run finds both runs done and runs nothing
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0
    assert "reproduce: 2/2 runs done" in again.stdout.splitlines()[0]


# -- car-exploration: methods that do not improve on another ---------------------------------

CAR = FIGURES["car-exploration"]
CARVEL = CAR.domain("carvel")


def _car_rows(means: dict[str, tuple[float, float]]) -> list[ResultRow]:
    """One episode per seed with the given rewards (two seeds per agent)."""
    return [ResultRow(agent, "carvel", seed, 1, reward, 100, 1.0)
            for agent, rewards in means.items() for seed, reward in enumerate(rewards, 1)]


def test_the_car_exploration_entry() -> None:
    assert CAR.agents[0] == "texplore" and len(CAR.agents) == 7
    assert "texplore:exploration=boltzmann:temperature=0.2" in CAR.agents
    assert "texplore:exploration=vanir:variance=10:novelty=0" in CAR.agents
    assert CAR.envs == ("carvel",) and CARVEL.better == "higher"
    assert CAR.seeds >= 5 and CAR.max_steps == 100
    assert "1,000" in CAR.notes


def test_none_ahead_on_hand_made_results() -> None:
    # greedy -1000, -1200. "worse": a lower mean. "level": 100 better, each side's sample
    # variance 20000, t = 100 / sqrt(20000) = 0.707, p (df 2) = 0.553 >= 0.05. "ahead": 900
    # better, t = 6.36, p = 0.0238 < 0.05.
    rows = _car_rows({"greedy": (-1000, -1200), "worse": (-1100, -1300),
                      "level": (-900, -1100), "ahead": (-100, -300)})
    verdict = none_ahead(("worse", "level"), "greedy", (CARVEL,), 1, 1)(rows)
    assert verdict.reproduced is True
    assert verdict.stats["carvel.p"] == pytest.approx(welch_p_df2(100 / math.sqrt(20000)),
                                                      rel=1e-9)
    assert "worse vs greedy: carvel: worse's mean is not higher" in verdict.why
    refuted = none_ahead(("worse", "ahead"), "greedy", (CARVEL,), 1, 1)(rows)
    assert refuted.reproduced is False
    assert refuted.stats["carvel.p"] == pytest.approx(welch_p_df2(900 / math.sqrt(20000)),
                                                      rel=1e-9)
    assert refuted.why.startswith("ahead vs greedy: carvel: higher mean, p = 0.0238")
    unrun = none_ahead(("level", "absent"), "greedy", (CARVEL,), 1, 1)(rows)
    assert unrun.reproduced is None and "absent not run on carvel" in unrun.why
    # Ahead beats "not checked": one agent ahead refutes the claim whatever is missing.
    assert none_ahead(("ahead", "absent"), "greedy", (CARVEL,), 1, 1)(rows).reproduced is False
