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

from deploy.fleet_episodes import FleetEpisodes, actor_episodes_name
from services.agents import agent
from shared.config import Config, dump
from shared.metrics import metrics_file_name, write_json_atomic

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


def instance_ids(base: str, count: int) -> list[str]:
    """One id per instance: ``base`` itself alone, else ``base``'s stem numbered from 0
    (``actor0`` gives actor0, actor1, ...)."""
    if count == 1:
        return [base]
    stem = base.rstrip("0123456789") or base
    return [f"{stem}{i}" for i in range(count)]


# Seeds of a fleet's envs lie this far apart, so no two actors see the same episodes.
FLEET_SEED_STRIDE = 1000


@dataclass
class Child:
    name: str
    command: list[str]
    log_path: Path
    service: str = ""
    service_id: str = ""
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
        self.children = {c.name: c for c in self._children(config, run_dir)}
        self.services = list(self.children)
        self.actor_ids = [c.service_id for c in self.children.values() if c.service == "actor"]
        self.fleet = (FleetEpisodes(run_dir, self.actor_ids) if len(self.actor_ids) > 1
                      else None)
        self.episode_rows_seen = 0
        self.rewards: list[float] = []
        if resume:
            self._load_previous()
        self.peak_rss = 0
        self.peak_rss_by: dict[str, int] = {}
        self.started = time.monotonic()

    @staticmethod
    def _children(config: Config, run_dir: Path) -> list[Child]:
        """The router, then each service's processes: a fleet's N envs and N actors (actor
        i acts in env i), one learner (or S shards of one, each told its part), P planners,
        each with its own id and seed."""
        base = [sys.executable, "-m", "rtmba"]
        config_path = run_dir / "config.toml"
        common = ["--config", str(config_path), "--run-dir", str(run_dir)]
        n, p = config.run.actors, config.run.planners
        env_ids = instance_ids(config.env.id, n)
        actor_ids = instance_ids(config.actor.id, n)
        planner_ids = instance_ids(config.planner.id, p)
        shards = config.run.learner_shards
        learner_ids = instance_ids(config.learner.id, shards)

        def child(service: str, service_id: str, alone: bool, extra: list[str]) -> Child:
            name = service if alone else service_id
            return Child(name, [*base, service, *common, *extra],
                         run_dir / "logs" / f"{name}.log", service=service,
                         service_id=service_id)

        children = [Child("router", [*base, "router", "--config", str(config_path)],
                          run_dir / "logs" / "router.log", service="router",
                          service_id="router")]
        for i, (env_id, actor_id) in enumerate(zip(env_ids, actor_ids, strict=True)):
            extra = [] if n == 1 else [
                "--id", env_id, "--seed", str(config.env.seed + FLEET_SEED_STRIDE * i),
                "--episodes-file", actor_episodes_name(actor_id)]
            children.append(child("env", env_id, n == 1, extra))
        for k, learner_id in enumerate(learner_ids):
            # Every shard has the learner's seed: its forests are the unsharded model's.
            extra = [] if shards == 1 else ["--id", learner_id, "--shard", f"{k}/{shards}"]
            children.append(child("learner", learner_id, shards == 1, extra))
        # Model-free agents publish their policy from the learner: no planner runs.
        if agent(config.learner.agent).planner_name is not None:
            for j, planner_id in enumerate(planner_ids):
                extra = [] if p == 1 else ["--id", planner_id,
                                           "--seed", str(config.planner.seed + j)]
                children.append(child("planner", planner_id, p == 1, extra))
        for i, (env_id, actor_id) in enumerate(zip(env_ids, actor_ids, strict=True)):
            extra = [] if n == 1 else ["--id", actor_id, "--env-id", env_id,
                                       "--seed", str(config.actor.seed + i)]
            children.append(child("actor", actor_id, n == 1, extra))
        return children

    def _of(self, service: str) -> list[Child]:
        return [c for c in self.children.values() if c.service == service]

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
        if self.fleet is not None:
            self.fleet.merge()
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
                by = f"  {row['actor']}" if row.get("actor") else ""
                print(f"episode {int(row['episode']):5d}  reward {reward:9.2f}  "
                      f"steps {int(row['steps']):5d}  mean(last {len(recent)}) "
                      f"{sum(recent) / len(recent):9.2f}  [{elapsed:7.1f} s]{by}", flush=True)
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
        # Actors first so nothing acts on a half-stopped system; router last.
        order = [*self._of("actor"), *self._of("planner"), *self._of("learner"),
                 *self._of("env"), *self._of("router")]
        actors = [c for c in self._of("actor") if c.alive()]
        if actors:
            # The actors send their last batched experiences as they exit; the learner gets
            # until it has learned them before it is stopped too.
            for c in actors:
                c.proc.send_signal(signal.SIGTERM)
            give_up = time.monotonic() + grace_s
            for c in actors:
                try:
                    c.proc.wait(timeout=max(0.1, give_up - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            self._drain_learner(drain_s)
        for c in order:
            if c.alive():
                c.proc.send_signal(signal.SIGTERM)
        give_up = time.monotonic() + grace_s
        for c in order:
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.1, give_up - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()
        self.write_services()

    def _read_metrics(self, child: Child) -> dict[str, Any]:
        path = self.run_dir / "metrics" / metrics_file_name(child.service, child.service_id)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def _drain_learner(self, timeout_s: float) -> None:
        learners = [c for c in self._of("learner") if c.alive()]
        if not learners:
            return
        sent = 0
        for c in self._of("actor"):
            count = self._read_metrics(c).get("experiences_sent")
            if not isinstance(count, int | float):
                return
            sent += int(count)
        give_up = time.monotonic() + timeout_s
        while time.monotonic() < give_up and all(c.alive() for c in learners):
            if all(self._learned(c) >= sent for c in learners):
                return
            time.sleep(0.05)

    def _learned(self, learner: Child) -> int:
        values = self._read_metrics(learner)
        return int(values.get("learned", 0)) - int(values.get("seed_experiences", 0))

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
        for c in self.children.values():
            if c.service == "router":
                continue
            data = self._read_metrics(c)
            data.pop("_state", None)
            data.pop("_written", None)
            services[c.name] = data
        first = {s: self._of(s)[0].name for s in ("env", "actor", "learner", "planner")
                 if self._of(s)}
        actor = services.get(first.get("actor", ""), {})
        learner = services.get(first.get("learner", ""), {})
        planner = services.get(first.get("planner", ""), {})
        for key in ("ticks", "deadline_misses", "fallback_actions", "experiences_sent"):
            actor.setdefault(key, 0)
        actor.setdefault("lateness_ms", {"p50": 0.0, "p99": 0.0, "max": 0.0, "n": 0})
        learner.setdefault("model_versions", 0)
        learner.setdefault("learned", 0)
        planner.setdefault("updates", 0)
        sent = sum(int(services[c.name].get("experiences_sent", 0) or 0)
                   for c in self._of("actor"))
        metrics: dict[str, Any] = {
            "actor": actor,
            "env": services.get(first.get("env", ""), {}),
            "learner": learner,
            "planner": planner,
            "experiences": {"sent": sent, "learned": learner["learned"]},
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
        # A fleet or several planners: every instance's own metrics as well, by id.
        for service in ("env", "actor", "learner", "planner"):
            many = self._of(service)
            if len(many) > 1:
                metrics[f"{service}s"] = {c.service_id: services[c.name] for c in many}
        write_json_atomic(self.run_dir / "metrics.json", metrics)
        return metrics

    def _print_summary(self) -> None:
        if not self.rewards:
            return
        print(f"rtmba: {len(self.rewards)} episodes, mean reward "
              f"{sum(self.rewards) / len(self.rewards):.2f}; results in {self.run_dir}")
        print(f"  episodes.csv, metrics.json, services.json, config.toml, logs/ in {self.run_dir}")
