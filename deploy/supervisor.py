"""The single-host supervisor behind ``rtmba run``.

Starts a zenoh router and the four services as separate OS processes, restarts any that
dies (with backoff, counted), prints each episode as it finishes, and when the env has
finished the requested episodes stops everything and writes ``metrics.json``.
Children die with the supervisor (PR_SET_PDEATHSIG), so nothing outlives a run.
"""

from __future__ import annotations

import csv
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil

from services.agents import agent
from shared.config import Config, dump
from shared.metrics import write_json_atomic

SERVICE_ORDER = ["router", "env", "learner", "planner", "actor"]
BACKOFF_START_S = 0.5
BACKOFF_MAX_S = 10.0
HEALTHY_AFTER_S = 20.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:
    # Linux: the kernel sends SIGKILL to the child when the supervisor thread exits.
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@dataclass
class Child:
    name: str
    command: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    started_at: float = 0.0
    failures_in_row: int = 0
    restart_at: float | None = None
    history: list[dict[str, Any]] = field(default_factory=list)

    def start(self) -> None:
        log = self.log_path.open("ab")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            self.command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=env, preexec_fn=_die_with_parent,
        )
        log.close()
        self.started_at = time.monotonic()
        self.restart_at = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class Supervisor:
    def __init__(self, config: Config, run_dir: Path, episodes: int | None, quiet: bool = False,
                 timeout_s: float | None = None, resume: bool = False,
                 total_steps: int | None = None) -> None:
        self.config = config
        self.run_dir = run_dir
        self.episodes = episodes
        self.total_steps = total_steps  # a step budget ends the run instead (or as well)
        self.steps_done = 0
        self.quiet = quiet
        self.timeout_s = timeout_s
        self.stopping = False
        self.signalled: int | None = None
        (run_dir / "logs").mkdir(parents=True, exist_ok=True)
        self.config_path = run_dir / "config.toml"
        self.config_path.write_text(dump(config))
        base = [sys.executable, "-m", "rtmba"]
        common = ["--config", str(self.config_path), "--run-dir", str(run_dir)]
        # Model-free agents publish their policy from the learner: no planner runs.
        runs_planner = agent(config.learner.agent).planner is not None
        self.services = [n for n in SERVICE_ORDER if n != "planner" or runs_planner]
        self.children = {
            name: Child(name, [*base, name, *common], run_dir / "logs" / f"{name}.log")
            for name in self.services
        }
        self.children["router"].command = [*base, "router", "--config", str(self.config_path)]
        self.episode_rows_seen = 0
        self.rewards: list[float] = []
        if resume:
            self._load_previous()
        self.peak_rss = 0
        self.peak_rss_by: dict[str, int] = {}
        self.started = time.monotonic()

    def _load_previous(self) -> None:
        """On resume: the episodes already done and the restarts already counted."""
        path = self.run_dir / "episodes.csv"
        if path.exists():
            with path.open() as fh:
                rows = [r for r in csv.DictReader(fh) if r.get("total_steps")]
            self.rewards = [float(r["reward"]) for r in rows]
            self.episode_rows_seen = len(rows)
            self.steps_done = int(rows[-1]["total_steps"]) if rows else 0
        previous = self.run_dir / "metrics.json"
        if previous.exists():
            try:
                counted = json.loads(previous.read_text()).get("services", {})
            except ValueError:
                counted = {}
            for name, child in self.children.items():
                child.restarts = int(counted.get(name, {}).get("restarts", 0))

    # -- bookkeeping -------------------------------------------------------------------

    def write_services(self) -> None:
        write_json_atomic(self.run_dir / "services.json", [
            {"name": c.name, "pid": c.pid, "command": c.command, "restarts": c.restarts,
             "alive": c.alive(), "log": str(c.log_path)}
            for c in self.children.values()
        ])

    def _sample_memory(self) -> None:
        total = 0
        for c in self.children.values():
            if c.alive():
                try:
                    rss = psutil.Process(c.pid).memory_info().rss
                except psutil.Error:
                    continue
                total += rss
                self.peak_rss_by[c.name] = max(self.peak_rss_by.get(c.name, 0), rss)
        self.peak_rss = max(self.peak_rss, total)

    def _print_new_episodes(self) -> int:
        path = self.run_dir / "episodes.csv"
        if not path.exists():
            return 0
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
        complete = [r for r in rows if r.get("total_steps")]
        for row in complete[self.episode_rows_seen:]:
            self.steps_done = int(row["total_steps"])
            reward = float(row["reward"])
            self.rewards.append(reward)
            if not self.quiet:
                recent = self.rewards[-10:]
                elapsed = time.monotonic() - self.started
                print(f"episode {int(row['episode']):5d}  reward {reward:9.2f}  "
                      f"steps {int(row['steps']):5d}  mean(last {len(recent)}) "
                      f"{sum(recent) / len(recent):9.2f}  [{elapsed:7.1f} s]", flush=True)
        self.episode_rows_seen = len(complete)
        return len(complete)

    # -- processes ---------------------------------------------------------------------

    def _wait_for_router(self, timeout_s: float = 15.0) -> None:
        endpoint = self.config.router.listen[0]
        host, _, port = endpoint.split("/", 1)[1].rpartition(":")
        host = host.strip("[]")
        give_up = time.monotonic() + timeout_s
        while time.monotonic() < give_up:
            if not self.children["router"].alive():
                raise RuntimeError(f"the router exited; see {self.children['router'].log_path}")
            try:
                with socket.create_connection((host, int(port)), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"the router did not listen on {endpoint} within {timeout_s:g} s")

    def start(self) -> None:
        self.children["router"].start()
        self._wait_for_router()
        for name in self.services[1:]:
            self.children[name].start()
        self.write_services()

    def _check_children(self) -> None:
        now = time.monotonic()
        changed = False
        for c in self.children.values():
            if c.alive():
                if c.failures_in_row and now - c.started_at > HEALTHY_AFTER_S:
                    c.failures_in_row = 0
                continue
            if c.restart_at is None:
                code = c.proc.returncode if c.proc else None
                delay = min(BACKOFF_START_S * 2 ** c.failures_in_row, BACKOFF_MAX_S)
                c.failures_in_row += 1
                c.restart_at = now + delay
                c.history.append({"exit_code": code, "at_s": round(now - self.started, 3)})
                print(f"rtmba: {c.name} (pid {c.pid}) exited with code {code}; "
                      f"restarting in {delay:.1f} s", file=sys.stderr, flush=True)
            elif now >= c.restart_at:
                c.restarts += 1
                c.start()
                changed = True
        if changed:
            self.write_services()

    def stop_all(self, grace_s: float = 5.0, drain_s: float = 2.0) -> None:
        # Actor first so nothing acts on a half-stopped system; router last.
        order = [n for n in ("actor", "planner", "learner", "env", "router")
                 if n in self.children]
        actor = self.children.get("actor")
        if actor is not None and actor.alive():
            # The actor sends its last batched experiences as it exits; the learner gets
            # until it has learned them before it is stopped too.
            actor.proc.send_signal(signal.SIGTERM)
            try:
                actor.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                pass
            self._drain_learner(drain_s)
        for name in order:
            c = self.children[name]
            if c.alive():
                c.proc.send_signal(signal.SIGTERM)
        give_up = time.monotonic() + grace_s
        for name in order:
            c = self.children[name]
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.1, give_up - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()
        self.write_services()

    def _drain_learner(self, timeout_s: float) -> None:
        learner = self.children.get("learner")
        if learner is None or not learner.alive():
            return
        metrics_dir = self.run_dir / "metrics"

        def read(name: str) -> dict[str, Any]:
            try:
                return json.loads((metrics_dir / f"{name}.json").read_text())
            except (OSError, ValueError):
                return {}

        sent = read("actor").get("experiences_sent")
        if not isinstance(sent, int | float):
            return
        give_up = time.monotonic() + timeout_s
        while time.monotonic() < give_up and learner.alive():
            values = read("learner")
            if values.get("learned", 0) - values.get("seed_experiences", 0) >= sent:
                return
            time.sleep(0.05)

    # -- the run -----------------------------------------------------------------------

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.signalled = signum
        self.stopping = True

    def _finished(self, episodes_done: int) -> bool:
        if self.episodes is not None and episodes_done >= self.episodes:
            return True
        return self.total_steps is not None and self.steps_done >= self.total_steps

    def run(self) -> int:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        code = 0
        try:
            self.start()
            last_mem = 0.0
            while not self.stopping:
                done = self._print_new_episodes()
                if self._finished(done):
                    break
                if self.timeout_s is not None and time.monotonic() - self.started > self.timeout_s:
                    target = (f"{self.steps_done} of {self.total_steps} steps"
                              if self.total_steps else f"{done} of {self.episodes} episodes")
                    print(f"rtmba: {target} after {self.timeout_s:g} s; giving up",
                          file=sys.stderr)
                    code = 1
                    break
                self._check_children()
                if time.monotonic() - last_mem > 1.0:
                    self._sample_memory()
                    last_mem = time.monotonic()
                time.sleep(0.1)
        except RuntimeError as exc:
            print(f"rtmba: error: {exc}", file=sys.stderr)
            code = 1
        finally:
            self.stop_all()
            self._print_new_episodes()
            self.write_metrics()
        if self.signalled is not None:
            print(f"rtmba: stopped by signal {self.signalled}; results so far in {self.run_dir}")
            return 128 + self.signalled
        if code == 0:
            self._print_summary()
        return code

    def write_metrics(self) -> dict[str, Any]:
        services: dict[str, Any] = {}
        for name in self.services:
            path = self.run_dir / "metrics" / f"{name}.json"
            data: dict[str, Any] = {}
            if path.exists():
                try:
                    data = json.loads(path.read_text())
                except ValueError:
                    data = {}
            data.pop("_state", None)
            data.pop("_written", None)
            services[name] = data
        actor = services.get("actor", {})
        learner = services.get("learner", {})
        planner = services.get("planner", {})
        for key in ("ticks", "deadline_misses", "fallback_actions", "experiences_sent"):
            actor.setdefault(key, 0)
        actor.setdefault("lateness_ms", {"p50": 0.0, "p99": 0.0, "max": 0.0, "n": 0})
        learner.setdefault("model_versions", 0)
        learner.setdefault("learned", 0)
        planner.setdefault("updates", 0)
        metrics = {
            "actor": actor,
            "env": services.get("env", {}),
            "learner": learner,
            "planner": planner,
            "experiences": {"sent": actor["experiences_sent"], "learned": learner["learned"]},
            "services": {c.name: {"restarts": c.restarts, "exits": c.history}
                         for c in self.children.values()},
            "run": {
                "episodes": len(self.rewards),
                "steps": self.steps_done,
                "wall_s": round(time.monotonic() - self.started, 3),
                "mean_reward": sum(self.rewards) / len(self.rewards) if self.rewards else None,
                "peak_rss_mb": round(self.peak_rss / 2**20, 1),
                "peak_rss_mb_by_service": {k: round(v / 2**20, 1)
                                           for k, v in sorted(self.peak_rss_by.items())},
            },
        }
        write_json_atomic(self.run_dir / "metrics.json", metrics)
        return metrics

    def _print_summary(self) -> None:
        if not self.rewards:
            return
        print(f"rtmba: {len(self.rewards)} episodes, mean reward "
              f"{sum(self.rewards) / len(self.rewards):.2f}; results in {self.run_dir}")
        print(f"  episodes.csv, metrics.json, services.json, config.toml, logs/ in {self.run_dir}")
