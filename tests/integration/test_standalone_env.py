"""rtmba's own actor, learner and planner learn on an env that uses nothing of rtmba.

Every process is real and started on its own: the router, examples/standalone_env.py
(only zenoh + msgpack), and ``python -m rtmba actor|learner|planner`` with ``--connect``
and ``--run``. The agent (R-Max + value iteration, budgeted mode) must learn every
experience the actor sent and end up walking the corridor optimally, well above a random
policy measured here on the same corridor.
"""

from __future__ import annotations

import importlib.util
import json
import random
import re
import socket
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest

from tests.integration.conftest import (
    REPO,
    Processes,
    free_port,
    read_json,
    rtmba_cmd,
    wait_for,
)

EXAMPLE = REPO / "examples" / "standalone_env.py"
DOC = REPO / "docs" / "protocol.md"
EPISODES = 15
LENGTH = 6
MAX_STEPS = 50


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("standalone_env", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def random_policy_mean_return(example: ModuleType, episodes: int = 2000) -> float:
    """The example's own Corridor, driven by uniformly random actions."""
    rng = random.Random(0)
    env = example.Corridor(LENGTH)
    total = 0.0
    for _ in range(episodes):
        env.reset()
        for _step in range(MAX_STEPS):
            _, reward, terminated = env.step(rng.randrange(3))
            total += reward
            if terminated:
                break
    return total / episodes


def wait_listening(port: int, timeout_s: float = 15.0) -> bool:
    def up() -> bool:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return True
        except OSError:
            return False

    return wait_for(up, timeout_s, 0.05)


def metric(path: Path, name: str) -> float:
    try:
        return float(read_json(path).get(name, 0))
    except (OSError, ValueError):
        return 0.0  # not written yet


def test_doc_includes_the_example_verbatim() -> None:
    text = DOC.read_text()
    blocks = re.findall(r"```python standalone_env\.py\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "docs/protocol.md must inline examples/standalone_env.py once"
    assert blocks[0] == EXAMPLE.read_text(), "docs/protocol.md is out of sync with the example"


@pytest.mark.slow
def test_rtmba_learns_on_a_standalone_env(processes: Processes, tmp_path: Path) -> None:
    started = time.monotonic()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run, run_dir, logs = "standalone", tmp_path / "run", tmp_path / "logs"
    logs.mkdir()
    bus = ["--connect", endpoint, "--run", run, "--run-dir", str(run_dir)]

    router = processes.start(rtmba_cmd("router", "--listen", endpoint), log=logs / "router.log")
    assert wait_listening(port), (logs / "router.log").read_text()
    env = processes.start(
        [sys.executable, str(EXAMPLE), "--connect", endpoint, "--run", run,
         "--episodes", str(EPISODES), "--length", str(LENGTH), "--max-steps", str(MAX_STEPS)],
        log=logs / "env.log",
    )
    services = {
        "learner": processes.start(rtmba_cmd("learner", *bus, "--agent", "rmax"),
                                   log=logs / "learner.log"),
        "planner": processes.start(rtmba_cmd("planner", *bus, "--algorithm", "value_iteration"),
                                   log=logs / "planner.log"),
        "actor": processes.start(rtmba_cmd("actor", *bus, "--rollouts", "1"),
                                 log=logs / "actor.log"),
    }

    def all_logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(logs.iterdir()))

    try:
        code = env.wait(timeout=45)
    except Exception:
        raise AssertionError(f"the example env did not finish\n{all_logs()}") from None
    assert code == 0, all_logs()
    for name, proc in [("router", router), *services.items()]:
        assert proc.poll() is None, f"{name} exited with {proc.returncode}\n{all_logs()}"

    # The env's report: one line per episode, then a JSON summary.
    out = (logs / "env.log").read_text()
    summary_lines = [line for line in out.splitlines() if line.startswith("summary ")]
    assert summary_lines, all_logs()
    summary = json.loads(summary_lines[-1].removeprefix("summary "))
    returns, steps = summary["returns"], summary["steps"]
    assert summary["episodes"] == EPISODES and len(returns) == EPISODES
    assert summary["rejected"] == {}, summary  # rtmba's actor sent only well-formed actions

    # Everything the actor sent was learned. Metrics files are written about once a second,
    # so both may still show an earlier moment when the env has finished: wait for the
    # count the env reports, not merely for the two files to agree.
    actor_json = run_dir / "metrics" / "actor.json"
    learner_json = run_dir / "metrics" / "learner.json"
    settled = wait_for(
        lambda: metric(actor_json, "experiences_sent") == sum(steps)
        == metric(learner_json, "learned"), 10.0, 0.2)
    sent, learned = metric(actor_json, "experiences_sent"), metric(learner_json, "learned")
    assert settled, f"actor sent {sent}, learner learned {learned}\n{all_logs()}"
    assert sent == sum(steps) == learned  # one experience per env step, none lost or invented

    # It learned the task: the last episodes walk straight to the goal (L - 1 steps),
    # which a policy that has not learned does not do, and beat a random policy.
    optimal_steps = LENGTH - 1
    optimal_return = -1.0 * (optimal_steps - 1) + 10.0
    assert steps[-3:] == [optimal_steps] * 3, summary
    assert returns[-3:] == [optimal_return] * 3, summary
    random_mean = random_policy_mean_return(load_example())
    late_mean = sum(returns[-5:]) / 5
    assert late_mean > random_mean + 10, (late_mean, random_mean)
    assert steps[0] > steps[-1], summary
    assert time.monotonic() - started < 60
