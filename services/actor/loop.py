"""The actor's control loop: one action per tick, never waiting on another service.

Two modes:
- real time: ticks at ``rate_hz`` on absolute deadlines; each tick answers the newest
  observation with the newest policy it holds (or a counted fallback action);
- budgeted: acts as soon as the planner reports the budget of planning updates from
  the current state and the newest model (or after ``budget_timeout_s``), so experiments
  run as fast as the machine allows and do not depend on its speed.

Observations arrive on another thread (:meth:`ActorLoop.on_observation`); each pair of
consecutive observations of one episode becomes an experience, logged and published
there, so none is missed even when two arrive between ticks.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from services.actor.clock import SpinMargin, sleep_until
from services.actor.experience_sender import ExperienceSender
from services.actor.policy_table import PolicyTable, Row
from services.actor.tick_board import TickBoard, pin_this_thread, ticker_cpus
from shared.choice import best_actions, explore
from shared.config import ActorConfig
from shared.experience_log import ExperienceLog
from shared.messages import Action, Observation, Policy
from shared.metrics import Metrics


class ActorLoop:
    def __init__(self, cfg: ActorConfig, run: str, num_actions: int, log: ExperienceLog,
                 metrics: Metrics, publish_action: Callable[[Action], None],
                 send_experience: ExperienceSender,
                 stop: threading.Event,
                 remember: Callable[[Observation], None] | None = None,
                 last_seen: Observation | None = None) -> None:
        self.cfg = cfg
        self.run = run
        self.num_actions = num_actions
        self.log = log
        self.metrics = metrics
        self.publish_action = publish_action
        self.sender = send_experience
        self.stop = stop
        self.rng = np.random.default_rng(cfg.seed)
        self.table = PolicyTable()
        self._cond = threading.Condition()
        self._tick_lock = threading.Lock()  # one ticker at a time does a tick's work
        self._newest: Observation | None = None
        # The last observation before a restart, so the transition that spans the
        # restart still becomes an experience.
        self._prev: Observation | None = last_seen
        self._remember = remember
        self._arrivals = 0
        self._answered_arrival = 0
        self._last_answer: Action | None = None
        self._next_seq = log.next_seq
        self._io_lock = threading.Lock()
        self.last_experience_seq = log.next_seq - 1

    # -- inputs (bus threads) ----------------------------------------------------------

    def on_observation(self, obs: Observation) -> None:
        record = None
        with self._cond:
            newest = self._newest
            if newest is not None and obs.seq < newest.seq:
                self.metrics.inc("rejected.out_of_order")
                return
            fresh = newest is None or obs.seq != newest.seq
            if fresh:
                record = self._make_experience(obs)
                self._prev = obs
            else:
                self.metrics.inc("duplicate_observations")  # a lockstep re-publication
            self._newest = obs
            self._arrivals += 1
            self._cond.notify_all()
        # Disk and bus work happen outside the lock the tick thread takes.
        with self._io_lock:
            if record is not None:
                self.log.append(record)
                self.sender.add(record)
            # The log's last experience already records the observation it ended in;
            # only an observation that made none (an episode's first) needs remembering.
            if fresh and record is None and self._remember is not None:
                self._remember(obs)

    def _make_experience(self, obs: Observation) -> dict[str, Any] | None:
        prev = self._prev
        if (prev is None or obs.last_action is None or obs.episode != prev.episode
                or obs.step != prev.step + 1 or prev.terminated or prev.truncated):
            return None
        seq = self._next_seq
        self._next_seq += 1
        answer = self._last_answer
        self.last_experience_seq = seq
        return {
            "seq": seq, "episode": obs.episode, "step": prev.step, "s": prev.state,
            "a": obs.last_action, "r": obs.reward, "s2": obs.state,
            "terminal": obs.terminated, "truncated": obs.truncated,
            "model_version": answer.model_version if answer and answer.seq == prev.seq else -1,
            "obs_seq": obs.seq,
        }

    def on_policy(self, msg: Policy, backfill: bool = False) -> None:
        """A policy message: live, or (``backfill``) a reply to the late joiner's query."""
        # Merging swaps whole dicts or sets single keys (atomic under the GIL), so the
        # tick reads the table without waiting for this; the lock only wakes a waiter.
        self.table.merge(msg, backfill)
        self.metrics.inc("policies_received")
        if backfill:
            self.metrics.set("stale_policy_replies", self.table.stale_replies)
        if self.table.combined_rows:
            self.metrics.set("root_parallel_rows", self.table.combined_rows)
        with self._cond:
            self._cond.notify_all()

    # -- choosing ----------------------------------------------------------------------

    def _choose(self, q: np.ndarray) -> int:
        kind = self.cfg.exploration
        choice = explore(q, self.rng, kind, self.cfg.epsilon, self.cfg.tau)
        if kind != "greedy" and choice not in best_actions(q):
            self.metrics.inc("exploratory_actions")
        return choice

    def _fallback(self) -> int:
        if self.cfg.fallback == "first":
            return 0
        return int(self.rng.integers(self.num_actions))

    def _act(self, obs: Observation, row: Row | None, arrival: int) -> None:
        if self._last_answer is not None and self._last_answer.seq == obs.seq:
            action = self._last_answer  # the env asked again: answer the same way
        else:
            if row is None:
                choice, fallback = self._fallback(), True
                self.metrics.inc("fallback_actions")
            else:
                choice, fallback = self._choose(row.q), False
                self.metrics.observe("policy_age_ms", (time.monotonic() - row.received) * 1e3)
                self.metrics.set("last_model_version", row.model_version)
            action = Action(
                run=self.run, actor_id=self.cfg.id, seq=obs.seq, action=choice,
                model_version=row.model_version if row else -1,
                policy_version=row.policy_version if row else -1,
                fallback=fallback, t=time.time(),
            )
            self.metrics.inc("actions")
        self.publish_action(action)
        self._last_answer = action
        self._answered_arrival = arrival

    def _pending(self) -> tuple[Observation, int] | None:
        """The newest observation if it still needs an answer."""
        obs = self._newest
        if obs is None or self._arrivals == self._answered_arrival:
            return None
        if obs.terminated or obs.truncated:
            return None  # the env resets by itself
        return obs, self._arrivals

    # -- real time ---------------------------------------------------------------------

    def run_realtime(self) -> None:
        """Tick at ``rate_hz``; with ``backup_ticker`` a second thread on another CPU takes
        any tick the first has not taken ``backup_after_ms`` past its deadline."""
        period = 1.0 / self.cfg.rate_hz
        board = TickBoard(time.monotonic(), period)
        primary_cpu, backup_cpu = ticker_cpus(self.cfg.cpu, self.cfg.backup_ticker)
        # The latest late ticks (a quarter period or more) with their wall-clock times,
        # so a stall can be matched against what else happened on the machine then.
        self._stalls: deque[dict[str, float | str]] = deque(maxlen=32)
        backup = None
        if backup_cpu is not None:
            offset = min(self.cfg.backup_after_ms * 1e-3, period / 4)
            backup = threading.Thread(target=self._ticker, name="backup-ticker", daemon=True,
                                      args=(board, backup_cpu, offset, False))
            backup.start()
        self.metrics.set("ticker_cpus", [c for c in (primary_cpu, backup_cpu) if c is not None])
        self._ticker(board, primary_cpu, 0.0, True)
        if backup is not None:
            backup.join(timeout=2 * period + 1.0)

    def _ticker(self, board: TickBoard, cpu: int | None, offset: float, primary: bool) -> None:
        pin_this_thread(cpu)
        period = board.period
        # Only the primary spins: the backup's offset already is its tolerance.
        margin = SpinMargin(self.cfg.spin_us * 1e-6 if primary else 0.0, self.cfg.spin_quantile)
        spin = margin.value
        tick = 0
        while not self.stop.is_set():
            tick = board.next_tick(tick)
            deadline = board.deadline(tick)
            spin = margin.update(sleep_until(deadline + offset, spin))
            woke = time.monotonic()
            with self._tick_lock:
                taken, missed = board.claim(tick, woke)
                if taken is None:
                    continue  # the other ticker acted for this one
                if missed:  # nobody woke for whole periods: count and skip them
                    self.metrics.inc("deadline_misses", missed)
                late = woke - deadline
                tick, deadline = taken, board.deadline(taken)
                if not primary:
                    self.metrics.inc("backup_ticks")
                self._tick(woke, deadline, late, period, primary)
            if primary and tick % 64 == 0:
                self.metrics.set("spin_us", round(spin * 1e6, 1))

    def _tick(self, woke: float, deadline: float, late: float, period: float,
              primary: bool) -> None:
        """One tick's work: answer the newest observation, then send due experiences."""
        wait_start = time.monotonic()
        with self._cond:
            self.metrics.observe("lock_wait_ms", (time.monotonic() - wait_start) * 1e3)
            pending = self._pending()
            if pending is not None:
                obs, arrival = pending
                self._act(obs, self.table.lookup(obs.state), arrival)
            else:
                self.metrics.inc("idle_ticks")
        self.sender.poll()  # after the action: batched experiences never delay it
        done = time.monotonic()
        if done > deadline + period:
            self.metrics.inc("deadline_misses")
        if done - deadline >= period / 4:
            self._stalls.append({"t": round(time.time() - (done - deadline), 4),
                                 "late_ms": round(late * 1e3, 3),
                                 "work_ms": round((done - woke) * 1e3, 3),
                                 "by": "primary" if primary else "backup"})
            self.metrics.set("recent_stalls", list(self._stalls))
        self.metrics.inc("ticks")
        self.metrics.observe("lateness_ms", late * 1e3)
        self.metrics.observe("tick_work_ms", (done - woke) * 1e3)

    # -- budgeted ----------------------------------------------------------------------

    def _ready(self, obs: Observation, row: Row | None) -> bool:
        if row is None or row.origin.learned_from(self.cfg.id) < self.last_experience_seq:
            return False
        if row.complete:
            return True
        budget = self.cfg.rollouts or 1
        # A planner serving a fleet names the env of the root it planned from.
        if not (row.root_seq == obs.seq and row.root_env in ("", self.cfg.env_id)):
            return False
        if row.rollouts >= budget:
            return True
        # Root-parallel planners each search a share of the budget. One silent for longer
        # than the budget's timeout and missing from this root's search is taken as gone
        # (until it is heard again): the budget shrinks to the shares of those that
        # searched the root. The step it died in waits out the timeout, as before; the
        # next ones do not, and a planner the supervisor restarts within the timeout is
        # waited for at the full budget.
        known = self.table.planners()
        present = self.table.root_parts(obs.state)
        missing = known - present
        if (present and missing and self.table.silent(missing, self.cfg.budget_timeout_s)
                and row.rollouts * len(known) >= budget * len(present)):
            self.metrics.inc("budget_of_planners_heard")
            return True
        return False

    def run_budgeted(self) -> None:
        while not self.stop.is_set():
            with self._cond:
                pending = self._pending()
                if pending is None:
                    self._cond.wait(0.1)
                    continue
                obs, arrival = pending
                started = time.monotonic()
                give_up = started + self.cfg.budget_timeout_s
                row = self.table.lookup(obs.state)
                superseded = False
                while not self._ready(obs, row) and not self.stop.is_set():
                    remaining = give_up - time.monotonic()
                    if remaining <= 0:
                        self.metrics.inc("budget_timeouts")
                        break
                    self._cond.wait(min(remaining, 0.1))
                    if self._newest is not None and self._newest.seq != obs.seq:
                        superseded = True  # a free-running env moved on: answer the newest
                        break
                    row = self.table.lookup(obs.state)
                    arrival = self._arrivals
                if self.stop.is_set():
                    return
                if superseded:
                    continue
                self._act(obs, row, arrival)
                self.metrics.inc("ticks")
                self.metrics.observe("decision_ms", (time.monotonic() - started) * 1e3)

    def wait_for_first_policy(self) -> bool:
        """Readiness, before control starts: a planner warming up (loading a model,
        compiling) should not make the first actions fallbacks. Never called again."""
        give_up = time.monotonic() + self.cfg.wait_for_policy_s
        with self._cond:
            while self.table.empty and not self.stop.is_set():
                remaining = give_up - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(min(remaining, 0.1))
        return True

    def run_forever(self) -> None:
        if self.cfg.rollouts is None:
            self.run_realtime()
        else:
            self.run_budgeted()
