"""Summary statistics on hand-made data: t-intervals, lifetimes, windows, the tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from rtmba.runs import Run, read_results, write_results
from rtmba.summary import (
    default_windows,
    lifetime_reward,
    mean_ci,
    parse_windows,
    summarize,
    t_critical,
    write_summary,
)


def test_mean_ci_by_hand() -> None:
    s = mean_ci([1.0, 2.0, 3.0, 6.0])  # mean 3, sample sd sqrt(14/3), df 3: t = 3.182
    assert s.mean == 3.0 and s.n == 4
    assert s.half == pytest.approx(3.182 * math.sqrt(14 / 3) / 2)
    assert s.low == pytest.approx(3.0 - s.half) and s.high == pytest.approx(3.0 + s.half)
    one = mean_ci([5.0])
    assert one.half is None and one.fmt() == "5.0"
    assert mean_ci([1.0, 3.0]).fmt() == f"2.0 ± {12.706:.1f}"  # sd sqrt(2), /sqrt(2) = 1
    with pytest.raises(ValueError):
        mean_ci([])


def test_t_critical() -> None:
    assert t_critical(1) == 12.706 and t_critical(4) == 2.776 and t_critical(30) == 2.042
    assert t_critical(35) == 2.042  # between entries: the smaller df (wider)
    assert t_critical(1000) == 1.960
    with pytest.raises(ValueError):
        t_critical(0)


def test_lifetime_reward_prorates_the_straddling_episode() -> None:
    rewards, steps = [-10.0, -20.0, 5.0], [10, 20, 5]
    assert lifetime_reward(rewards, steps, 10) == -10.0
    assert lifetime_reward(rewards, steps, 20) == pytest.approx(-10.0 - 20.0 * 10 / 20)
    assert lifetime_reward(rewards, steps, 35) == -25.0
    assert lifetime_reward(rewards, steps, 1000) == -25.0  # shorter run: all of it
    assert lifetime_reward(rewards, steps, 0) == 0.0


def test_windows() -> None:
    assert default_windows(3) == [(1, 3)]
    assert default_windows(20) == [(1, 20)]
    assert default_windows(100) == [(1, 20), (21, 40), (41, 60), (61, 100)]
    assert default_windows(150)[-1] == (101, 150)
    assert parse_windows("1-10, 11-20") == [(1, 10), (11, 20)]
    for bad in ("5", "0-3", "4-2"):
        with pytest.raises(ValueError):
            parse_windows(bad)


def runs() -> list[Run]:
    return [
        Run("a", "taxi", 1, [-10.0, -5.0, 1.0, 2.0], [10, 5, 3, 2], [0.1] * 4),
        Run("a", "taxi", 2, [-20.0, -1.0, 3.0, 4.0], [20, 1, 3, 4], [0.1] * 4),
        Run("b", "taxi", 1, [-4.0, -4.0, -4.0, -4.0], [4, 4, 4, 4], [0.1] * 4),
        Run("b", "taxi", 2, [-2.0, -2.0, -2.0, -2.0], [2, 2, 2, 2], [0.1] * 4),
        Run("a", "mine", 1, [1.0, 1.0], [1, 1], [0.0, 0.0]),
    ]


def test_summarize() -> None:
    s = summarize(runs(), windows=[(1, 2), (3, 4)])
    taxi = s["taxi"]
    # The shortest taxi run (b, seed 2) has 8 steps: everyone is measured over 8 steps.
    assert taxi["lifetime"] == 8 and taxi["lifetime_nominal"] == 6000
    a = taxi["agents"]["a"]
    assert a["lifetime"]["values"] == pytest.approx([-10.0 * 8 / 10, -20.0 * 8 / 20])
    assert a["lifetime"]["mean"] == pytest.approx(-8.0)
    assert a["windows"]["1-2"]["values"] == [-15.0, -21.0]
    assert a["windows"]["1-2"]["mean"] == -18.0
    assert a["windows"]["1-2"]["ci95"] == pytest.approx(12.706 * math.sqrt(18.0) / math.sqrt(2))
    assert a["windows"]["3-4"]["per_episode"]["mean"] == pytest.approx(2.5)
    b = taxi["agents"]["b"]
    assert b["lifetime"]["values"] == [-8.0, -8.0] and b["lifetime"]["ci95"] == 0.0
    assert s["mine"]["lifetime"] is None and "lifetime" not in s["mine"]["agents"]["a"]
    # Default windows follow the fewest episodes.
    assert summarize(runs())["taxi"]["windows"] == ["1-4"]


def test_results_round_trip_and_files(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    assert write_results(path, runs()) == 18
    back = {(r.agent, r.env, r.seed): r for r in read_results(path)}
    for r in runs():
        got = back[(r.agent, r.env, r.seed)]
        assert got.rewards == r.rewards and got.steps == r.steps
    md = tmp_path / "summary.md"
    ref = {("taxi", "a", ""): {"1-2": -100.0, "3-4": 7.0}}
    s = write_summary(md, read_results(path), windows=[(1, 2), (3, 4)], reference=ref)
    text = md.read_text()
    assert "## taxi" in text and "## mine" in text
    assert "| a | 2 | -8.0 ± 0.0 | -18.0 ± 38.1 | 5.0 ± 25.4 |" in text
    assert "| a (rtmba) | -9.0 ± 19.1 | 2.5 ± 12.7 |" in text
    assert "| a (reference) | -100 | 7 |" in text
    assert json.loads(md.with_suffix(".json").read_text()) == json.loads(json.dumps(s))


def test_settings_are_rows_of_their_own_beside_their_own_reference(tmp_path: Path) -> None:
    binned = [Run("a", "taxi", s, [-4.0, -2.0], [4, 2], [0.0, 0.0], "nstates10") for s in (1, 2)]
    plain = [Run("a", "taxi", s, [-8.0, -6.0], [8, 6], [0.0, 0.0]) for s in (1, 2)]
    path = tmp_path / "results.csv"
    write_results(path, binned + plain)
    back = read_results(path)
    assert sorted(r.variant for r in back) == ["", "", "nstates10", "nstates10"]
    s = summarize(back, windows=[(1, 2)])
    agents = s["taxi"]["agents"]
    assert set(agents) == {"a", "a [nstates10]"}
    assert agents["a [nstates10]"]["windows"]["1-2"]["mean"] == -6.0
    assert agents["a"]["windows"]["1-2"]["mean"] == -14.0
    assert agents["a [nstates10]"]["variant"] == "nstates10" and agents["a"]["agent"] == "a"
    ref = {("taxi", "a", "nstates10"): {"1-2": -1.0}, ("taxi", "a", ""): {"1-2": -99.0}}
    write_summary(tmp_path / "summary.md", back, windows=[(1, 2)], reference=ref)
    text = (tmp_path / "summary.md").read_text()
    assert "| a [nstates10] (rtmba) | -3.0 ± 0.0 |" in text
    assert "| a [nstates10] (reference) | -1 |" in text
    assert "| a (rtmba) | -7.0 ± 0.0 |" in text and "| a (reference) | -99 |" in text


def test_results_without_a_variant_column_read_as_default_settings(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_text("agent,env,seed,episode,reward,steps,wall_s\n"
                    "a,taxi,1,2,-3,3,0.1\na,taxi,1,1,-5,5,0.1\n")
    (run,) = read_results(path)
    assert run.variant == "" and run.rewards == [-5.0, -3.0] and run.label == "a"


def test_modes_are_rows_of_their_own(tmp_path: Path) -> None:
    fast = Run("a", "taxi", 1, [-4.0], [4], [0.0], "", "10 Hz")
    budget = Run("a", "taxi", 1, [-8.0], [8], [0.0], "", "K 300")
    path = tmp_path / "results.csv"
    write_results(path, [fast, budget])
    back = read_results(path)
    assert sorted(r.label for r in back) == ["a, 10 Hz", "a, K 300"]
    agents = summarize(back, windows=[(1, 1)])["taxi"]["agents"]
    assert agents["a, 10 Hz"]["windows"]["1-1"]["mean"] == -4.0
    assert agents["a, K 300"]["mode"] == "K 300"
    # Both planned ways meet the same reference figures (the reference's settings).
    write_summary(tmp_path / "s.md", back, windows=[(1, 1)],
                  reference={("taxi", "a", ""): {"1-1": -9.0}})
    text = (tmp_path / "s.md").read_text()
    assert "| a, 10 Hz (rtmba) | -4.0 |" in text and "| a, K 300 (rtmba) | -8.0 |" in text
    assert text.count("| a (reference) | -9 |") == 2


def test_a_continuing_task_read_per_step_has_step_windows() -> None:
    from rtmba.summary import render_markdown

    per_step = [Run("texplore", "lightworld", s, [0.0] * 30 + [10.0] + [0.0] * 9, [1] * 40,
                    [0.0] * 40) for s in (1, 2)]
    s = summarize(per_step, windows=[(1, 20), (21, 40)])
    assert s["lightworld"]["window_unit"] == "steps"
    assert s["lightworld"]["agents"]["texplore"]["windows"]["21-40"]["mean"] == 10.0
    assert "cumulative reward, steps 21-40" in render_markdown(s, per_step)
    assert summarize(runs(), windows=[(1, 2)])["taxi"]["window_unit"] == "episodes"
