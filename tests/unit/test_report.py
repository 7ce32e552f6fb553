"""rtmba summary on run directories: the table a person reads, and the errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rtmba.report import main


def _run_dir(path: Path, seed: int, options: str, rewards: list[float]) -> None:
    path.mkdir(parents=True)
    (path / "config.toml").write_text(
        f'[run]\nagent = "texplore"\nseed = {seed}\n\n[env]\nname = "mountaincar"\n' + options)
    (path / "episodes.csv").write_text(
        "episode,reward,steps,wall_s,terminal,total_steps\n"
        + "".join(f"{i + 1},{r},{-int(r)},1.0,1,0\n" for i, r in enumerate(rewards)))


def test_summary_of_run_dirs_meets_the_reference_of_the_same_settings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bins = '\n[env.options]\nbins = "10"\nbin_align = "zero"\n'
    _run_dir(tmp_path / "runs" / "b1", 1, bins, [-100.0] * 10 + [-50.0] * 10)
    _run_dir(tmp_path / "runs" / "b2", 2, bins, [-80.0] * 10 + [-70.0] * 10)
    _run_dir(tmp_path / "runs" / "plain", 1, "", [-500.0] * 20)
    out = tmp_path / "table"
    assert main([str(tmp_path / "runs"), "--windows", "1-10,11-20", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text == (out / "summary.md").read_text()
    # Binned runs are one row, beside the reference's --nstates 10 run (-71, -60) ...
    assert "| texplore [nstates10] | 2 |" in text
    assert "| texplore [nstates10] (rtmba) | -90.0 ± 127.1 | -60.0 ± 127.1 |" in text
    assert "| texplore [nstates10] (reference) | -71 | -60 |" in text
    # ... and the default run is not pooled with them; its reference has no such window.
    assert "| texplore | 1 |" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mountaincar"]["agents"]["texplore"]["windows"]["1-10"]["mean"] == -5000.0


def test_summary_lifetime_and_episodes_flags(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    _run_dir(tmp_path / "r", 1, "", [-10.0, -20.0, -30.0])
    assert main([str(tmp_path / "r"), "--lifetime", "20", "--episodes", "2"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    mc = summary["mountaincar"]
    assert mc["lifetime"] == 20 and mc["agents"]["texplore"]["episodes"] == 2
    # 10 steps of -10, then 10 of the 20-step episode's -20.
    assert mc["agents"]["texplore"]["lifetime"]["mean"] == -20.0
    assert "steps 1-20" in capsys.readouterr().out


def test_summary_refuses_what_it_cannot_read(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "nowhere")]) == 2
    assert "not a directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 1
    assert "no finished episodes" in capsys.readouterr().err
    for bad in (["--windows", "4-2"], ["--lifetime", "0"], ["--episodes", "x"]):
        with pytest.raises(SystemExit) as exc:
            main([str(tmp_path / "empty"), *bad])
        assert exc.value.code == 2
