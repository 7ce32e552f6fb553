"""Env service: steps an Environment and publishes what happens on the bus.

Lockstep: publish an observation, wait for the action answering its ``seq`` (re-publish
after ``lockstep_timeout_s`` so a restarted actor catches up), step. Free-running: step
at ``rate_hz`` with the newest action, as a physical robot would.
"""

from __future__ import annotations

import csv
import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from services.env.base import Environment
from services.env.env_spec import observation_problem
from services.env.seeds import read_seeds
from shared.config import BusConfig, EnvConfig
from shared.messages import Action, Description, ExperienceBatch, Observation
from shared.ratelog import RateLimitedLog
from shared.service import ServiceRuntime
from shared.validation import action_check


class EpisodeLog:
    """episodes.csv, one row per finished episode, flushed as it is written."""

    COLUMNS = ["episode", "reward", "steps", "wall_s", "terminal", "total_steps"]

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.rows = 0
        self.total_steps = 0
        if path is not None and path.exists():
            with path.open() as fh:
                rows = list(csv.DictReader(fh))
            self.rows = len(rows)
            self.total_steps = int(rows[-1]["total_steps"]) if rows else 0

    def append(self, reward: float, steps: int, wall_s: float, terminal: bool) -> None:
        self.rows += 1
        self.total_steps += steps
        if self.path is None:
            return
        new = not self.path.exists()
        with self.path.open("a", newline="") as fh:
            writer = csv.writer(fh)
            if new:
                writer.writerow(self.COLUMNS)
            writer.writerow([self.rows, f"{reward:.6g}", steps, f"{wall_s:.3f}",
                             int(terminal), self.total_steps])


class EnvService:
    def __init__(self, env: Environment, cfg: EnvConfig, run: str, bus: BusConfig,
                 run_dir: str | None) -> None:
        self.env = env
        self.cfg = cfg
        self.file_seeds: list[Any] = []
        if cfg.seeds_file:  # checked before joining the bus, so a bad file stops us cleanly
            self.file_seeds = read_seeds(cfg.seeds_file, env.spec)
        self.rt = ServiceRuntime("env", cfg.id, run, bus, run_dir)
        self.spec = env.spec
        self.keys = self.rt.bus.keys
        self._ratelog = RateLimitedLog(self.rt.log)
        self.description = Description(
            run=run, env_id=cfg.id, spec=self.spec, max_steps=cfg.max_steps, mode=cfg.mode,
            rate_hz=cfg.rate_hz if cfg.mode == "free" else None,
        )
        self.episodes = EpisodeLog(self.rt.run_dir / cfg.episodes_file if self.rt.run_dir else None)
        self.state_path = (self.rt.state_dir() or Path()) / "env.json" if run_dir else None
        self.seq = self._restore_seq()
        self._action_lock = threading.Condition()
        self._latest_action: Action | None = None
        self._obs_pub = self.rt.bus.publisher(self.keys.env_observation(cfg.id),
                                              drop_when_congested=False)
        self._desc_pub = self.rt.bus.publisher(self.keys.env_description(cfg.id),
                                               drop_when_congested=False)
        self.rt.bus.subscribe(self.keys.env_action(cfg.id), Action, self._on_action,
                              check=action_check(self.spec.num_actions))
        self.rt.bus.queryable(self.keys.env_description(cfg.id), lambda _p: [self.description])
        self.rt.bus.queryable(self.keys.env_seeds(cfg.id), self._seeds_reply)
        self.rt.bus.liveliness("env", cfg.id)
        self._desc_pub.put(self.description)

    # -- persistence -------------------------------------------------------------------

    def _restore_seq(self) -> int:
        if self.state_path is None or not self.state_path.exists():
            return 0
        saved = json.loads(self.state_path.read_text())
        # Skip past anything the lost partial episode may have published.
        return int(saved["seq"]) + self.cfg.max_steps + 2

    def _save_seq(self) -> None:
        if self.state_path is not None:
            tmp = self.state_path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"seq": self.seq, "episodes": self.episodes.rows}))
            tmp.replace(self.state_path)

    # -- bus handlers ------------------------------------------------------------------

    def _on_action(self, action: Action) -> None:
        with self._action_lock:
            if self._latest_action is None or action.seq >= self._latest_action.seq:
                self._latest_action = action
            else:
                self.rt.metrics.inc("rejected.out_of_order")
            self._action_lock.notify_all()

    def _seeds_reply(self, _params: dict[str, str]) -> list[Any]:
        from shared.validation import transitions_to_experiences

        seeds = [*self.env.hints(), *self.file_seeds]
        return [ExperienceBatch(run=self.rt.bus.run, source=f"env/{self.cfg.id}",
                                experiences=transitions_to_experiences(
                                    seeds, self.rt.bus.run, f"env-{self.cfg.id}"))]

    # -- the loop ----------------------------------------------------------------------

    def _publish(self, state: np.ndarray, episode: int, step: int, reward: float,
                 terminated: bool, truncated: bool,
                 last_action: int | None) -> Observation | None:
        problem = observation_problem(self.spec, state, reward)
        if problem is not None:
            # Refused, not published: the episode is abandoned, nothing bad is learned.
            self.rt.metrics.inc("rejected.bad_state")
            self.rt.metrics.inc("abandoned_episodes")
            self._ratelog.warning(
                "refused a bad observation",
                f"env {self.spec.name} episode {episode} step {step}: {problem}; "
                "not published, episode abandoned")
            return None
        obs = Observation(
            run=self.rt.bus.run, env_id=self.cfg.id, seq=self.seq, episode=episode, step=step,
            state=np.asarray(state, dtype=np.float64).tolist(), reward=float(reward),
            terminated=terminated, truncated=truncated, last_action=last_action, t=time.time(),
        )
        self._obs_pub.put(obs)
        self.rt.metrics.inc("observations")
        return obs

    def _wait_action(self, obs: Observation) -> Action | None:
        """Lockstep: the action answering ``obs.seq``; None when stopping."""
        while not self.rt.stop.is_set():
            with self._action_lock:
                deadline = time.monotonic() + self.cfg.lockstep_timeout_s
                while True:
                    act = self._latest_action
                    if act is not None and act.seq == obs.seq:
                        return act
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self.rt.stop.is_set():
                        break
                    self._action_lock.wait(min(remaining, 0.2))
            if self.rt.stop.is_set():
                return None
            self.rt.metrics.inc("republished")
            self._obs_pub.put(obs)  # the actor may have missed it or restarted
        return None

    def _free_action(self, period: float, next_tick: float) -> Action | None:
        delay = next_tick - time.monotonic()
        if delay > 0:
            self.rt.stop.wait(delay)
        with self._action_lock:
            return self._latest_action

    def run(self) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.rate_hz
        log = self.rt.log
        log.info("serving %s (%s) as %s; %d episodes so far", self.spec.name, cfg.mode, cfg.id,
                 self.episodes.rows)
        while not self.rt.stop.is_set():
            if (cfg.episodes is not None and self.episodes.rows >= cfg.episodes) or (
                    cfg.total_steps is not None and self.episodes.total_steps >= cfg.total_steps):
                self.rt.metrics.set("done", True)
                self.rt.stop.wait(0.5)
                continue
            episode = self.episodes.rows
            state, _ = self.env.reset(seed=cfg.seed * 1_000_003 + episode)
            obs = self._publish(state, episode, 0, 0.0, False, False, None)
            ret, step, started = 0.0, 0, time.monotonic()
            if obs is None:
                self._end_episode(episode, ret, step, started, False)
                self.rt.stop.wait(0.1)  # an env whose resets are all bad must not spin
                continue
            last_sent = started
            next_tick = time.monotonic() + period
            while not self.rt.stop.is_set():
                if cfg.mode == "lockstep":
                    act = self._wait_action(obs)
                else:
                    act = self._free_action(period, next_tick)
                    next_tick += period
                    if act is None:
                        # Nothing to apply before the first action; repeat the observation
                        # so an actor that started after us sees it.
                        if time.monotonic() - last_sent > min(self.cfg.lockstep_timeout_s, 0.2):
                            self._obs_pub.put(obs)
                            last_sent = time.monotonic()
                        continue
                if act is None:
                    break
                state, reward, terminated, env_truncated, _ = self.env.step(act.action)
                step += 1
                budget_spent = (cfg.total_steps is not None
                                and self.episodes.total_steps + step >= cfg.total_steps)
                truncated = (env_truncated or step >= cfg.max_steps or budget_spent) \
                    and not terminated
                self.seq += 1
                self.rt.metrics.inc("steps")
                obs = self._publish(state, episode, step, reward, bool(terminated),
                                    truncated, act.action)
                if obs is not None:
                    ret += obs.reward
                if obs is None or terminated or truncated:
                    self._end_episode(episode, ret, step, started,
                                      obs is not None and bool(terminated))
                    break
        self._save_seq()

    def _end_episode(self, episode: int, ret: float, step: int, started: float,
                     terminated: bool) -> None:
        self.episodes.append(ret, step, time.monotonic() - started, terminated)
        self.seq += 1
        self._save_seq()
        self.rt.metrics.inc("episodes")
        self.rt.metrics.set("last_episode_reward", ret)
        self.rt.log.info("episode %d: reward %.6g in %d steps", episode + 1, ret, step)


def serve(env: Environment, cfg: EnvConfig, run: str, bus: BusConfig,
          run_dir: str | None) -> None:
    service = EnvService(env, cfg, run, bus, run_dir)
    try:
        service.run()
    finally:
        service.rt.close()
