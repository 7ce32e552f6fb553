"""Helpers shared by the benchmark scripts: run `rtmba run` as a real process, read results."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def rtmba_run(args: list[str], log: Path, stop_after_s: float | None = None,
              timeout_s: float = 3600) -> int:
    """Run ``rtmba run ARGS``; optionally SIGTERM it after ``stop_after_s``."""
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "rtmba", "run", *args], stdout=out,
                                stderr=subprocess.STDOUT, env=child_env(), cwd=REPO,
                                start_new_session=True)
        try:
            if stop_after_s is not None:
                try:
                    return proc.wait(timeout=stop_after_s)
                except subprocess.TimeoutExpired:
                    proc.send_signal(signal.SIGTERM)
            return proc.wait(timeout=timeout_s)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def episodes(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


def metrics(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "metrics.json").read_text())


def wait_for_file(path: Path, timeout_s: float) -> bool:
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        if path.exists():
            return True
        time.sleep(0.1)
    return False
