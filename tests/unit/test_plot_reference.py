"""Figures put a run beside the reference run of the same settings, or beside none."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtmba.plots import plot_env
from rtmba.reference import load_reference
from rtmba.runs import Run, read_run_dir, run_mode, run_variant


@pytest.mark.parametrize("env, conf, want", [
    ("mountaincar", {}, ""),
    ("mountaincar", {"env": {"options": {"bins": "10", "bin_align": "zero"}}}, "nstates10"),
    ("mountaincar", {"env": {"options": {"delay": "2"}}}, "delay2"),
    ("tworooms", {"env": {"options": {"delay": 2}}, "planner": {"options": {"history": 2}}},
     "delay2-hist2"),
    ("carvel", {}, "random"),
    ("carvel", {"env": {"options": {"lag": "true"}}}, "random-lag"),
    ("carvel", {"env": {"options": {"lag": "false"}}}, "random"),
    ("taxi", {"env": {"options": {"hints": "true"}}}, ""),
    ("taxi", {"env": {"options": {"hints": "false"}}}, "nohints"),
    ("taxi", {"env": {"options": {"deterministic": "true"}}}, "deterministictrue"),
])
def test_run_variant(env: str, conf: dict, want: str) -> None:
    assert run_variant(env, conf) == want


def test_every_variant_curve_and_window_is_found() -> None:
    ref = load_reference()
    curves = set(ref.curves)
    for key in [("mountaincar", "texplore", "nstates10"), ("mountaincar", "texplore", ""),
                ("carvel", "texplore", "random-lag"), ("tworooms", "texplore", "delay2-hist2"),
                ("taxi", "texplore", "")]:
        assert key in curves, key
    assert ref.windows[("mountaincar", "texplore", "nstates10")]["1-10"] == -71
    assert ref.windows[("carvel", "texplore", "random-lag")]["1-14"] == -4215
    assert ref.optimal("taxi") is not None


def _run_dir(path: Path, options: str) -> Path:
    path.mkdir(parents=True)
    (path / "config.toml").write_text(
        '[run]\nagent = "texplore"\nseed = 1\n\n[env]\nname = "mountaincar"\n' + options)
    (path / "episodes.csv").write_text(
        "episode,reward,steps,wall_s,terminal,total_steps\n"
        + "".join(f"{i},-{50 + i},{50 + i},1.0,1,{i * 60}\n" for i in range(1, 13)))
    return path


def test_a_binned_run_is_drawn_beside_the_binned_reference(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    binned = read_run_dir(_run_dir(tmp_path / "b", '\n[env.options]\nbins = "10"\n'))
    plain = read_run_dir(_run_dir(tmp_path / "p", ""))
    assert binned is not None and plain is not None
    assert (binned.variant, plain.variant) == ("nstates10", "")
    ref = load_reference()
    labels = {}
    for name, run in (("binned", binned), ("plain", plain), ("mixed", None)):
        runs = [run] if run is not None else [binned, plain]
        fig_path = plot_env("mountaincar", runs, tmp_path / f"{name}.png", ref)
        assert fig_path.stat().st_size > 0
        labels[name] = list(_last_labels)
    assert any("nstates10" in label for label in labels["binned"])
    assert any("reference" in label and "nstates10" not in label for label in labels["plain"])
    # Runs with different settings are two curves, each beside its own reference run.
    mixed = labels["mixed"]
    assert "texplore [nstates10] (1 seeds)" in mixed and "texplore (1 seeds)" in mixed
    assert sum("reference C++ (nstates10" in label for label in mixed) == 1
    assert sum("reference C++ (seed" in label for label in mixed) == 1


_last_labels: list[str] = []


@pytest.fixture(autouse=True)
def _capture_legend(monkeypatch: pytest.MonkeyPatch) -> None:
    """Record the legend labels of the figure ``plot_env`` saves."""
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def savefig(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        _last_labels.clear()
        for ax in self.axes:
            _last_labels.extend(t.get_text() for t in ax.get_legend().get_texts())
        return real(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)


def test_runs_keep_their_variant_through_plot_main(tmp_path: Path) -> None:
    from rtmba.runs import discover

    _run_dir(tmp_path / "runs" / "s1", '\n[env.options]\nbins = "10"\n')
    (run,) = discover([tmp_path / "runs"])
    assert run.variant == "nstates10" and isinstance(run, Run)


@pytest.mark.parametrize("actor, want", [
    ({"rate_hz": 10.0, "rollouts": 300}, "K 300"),
    ({"rate_hz": 10.0}, "10 Hz"),
    ({"rate_hz": 2.5, "rollouts": None}, "2.5 Hz"),
    ({}, ""),
])
def test_run_mode(actor: dict, want: str) -> None:
    assert run_mode({"actor": actor}) == want


def test_texplore_solving_its_forest_is_a_mode_of_its_own() -> None:
    vi = {"run": {"agent": "texplore"}, "planner": {"algorithm": "value_iteration"}}
    assert run_mode({**vi, "actor": {"rollouts": 1}}) == "VI"
    assert run_mode({**vi, "actor": {"rate_hz": 10.0}}) == "10 Hz, VI"
    # R-Max always solves its model by value iteration: its modes stay as they were.
    rmax = {"run": {"agent": "rmax"}, "planner": {"algorithm": "value_iteration"}}
    assert run_mode({**rmax, "actor": {"rollouts": 1}}) == "K 1"


def test_texplore_exploration_and_joint_effects_name_the_mode() -> None:
    base = {"run": {"agent": "texplore"}, "actor": {"rate_hz": 10.0}}
    assert run_mode(base) == "10 Hz"
    vanir = {**base, "planner": {"options": {"exploration": "vanir"}},
             "learner": {"options": {"joint": True}}}
    assert run_mode(vanir) == "10 Hz, VANIR, joint"
    assert run_mode({**base, "planner": {"algorithm": "value_iteration",
                                         "options": {"exploration": "ee"}},
                     "actor": {"rollouts": 1}}) == "VI, EE"
    # VANIR's weights name the run as the reference's VANIR run is named.
    assert run_variant("lightworld", {**vanir, "planner": {"options": {
        "exploration": "vanir", "variance": 1.0, "novelty": 3.0}}}) == "v1n3"
    assert run_variant("lightworld", base) == ""
    # Another agent's planner options are not TEXPLORE's exploration.
    assert run_mode({**vanir, "run": {"agent": "rmax"}}) == "10 Hz"


def test_runs_planned_another_way_are_curves_of_their_own(tmp_path: Path) -> None:
    fast = read_run_dir(_run_dir(tmp_path / "f", '\n[actor]\nrate_hz = 10.0\n'))
    budget = read_run_dir(_run_dir(tmp_path / "k", '\n[actor]\nrollouts = 300\n'))
    assert fast is not None and budget is not None
    assert (fast.label, budget.label) == ("texplore, 10 Hz", "texplore, K 300")
    plot_env("mountaincar", [fast, budget], tmp_path / "both.png", load_reference())
    assert "texplore, 10 Hz (1 seeds)" in _last_labels
    assert "texplore, K 300 (1 seeds)" in _last_labels
    # The reference run of these settings is drawn once, not once per curve.
    assert sum("reference C++" in label for label in _last_labels) == 1


def test_a_continuing_task_is_read_per_step(tmp_path: Path) -> None:
    from shared.experience_log import ExperienceLog

    run = tmp_path / "bus"
    run.mkdir()
    (run / "config.toml").write_text(
        '[run]\nagent = "texplore"\nseed = 2\n\n[env]\nname = "lightworld"\n'
        '\n[actor]\nrate_hz = 10.0\n')
    # Light World never ends: the whole run is one unfinished "episode" in episodes.csv.
    (run / "episodes.csv").write_text("episode,reward,steps,wall_s,terminal,total_steps\n")
    log = ExperienceLog(run / "state" / "actor-actor0" / "experiences.log")
    rewards = [10.0 if i in (40, 90) else 0.0 for i in range(120)]
    for i, r in enumerate(rewards):
        log.append({"seq": i, "episode": 0, "step": i, "s": [0.0], "a": 0, "r": r,
                    "s2": [0.0], "terminal": False, "truncated": False})
    log.close()
    got = read_run_dir(run)
    assert got is not None and got.rewards == rewards and got.steps == [1] * 120
    # An episodic task keeps its episodes.
    car = read_run_dir(_run_dir(tmp_path / "car", ""))
    assert car is not None and car.steps == [50 + i for i in range(1, 13)]


def test_the_reference_continuing_run_is_read_per_step() -> None:
    (run,) = load_reference().curves[("lightworld", "texplore", "v1n3")]
    assert len(run.rewards) == len(run.steps) == 2000 and set(run.steps) == {1}
    assert sum(run.rewards) == 0.0  # its VANIR run never left the first room
