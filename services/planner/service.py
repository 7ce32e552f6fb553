"""Planner service: newest model + the actors' current states in, action values out.

One planner serves every actor of a run: each env's newest observation is a root
(:mod:`services.planner.roots`), so a fleet's actors share the model loaded once and, for a
planner that solves the whole table (value iteration), one solve. Real time: plans
continuously on the newest model, from each live root in turn. Budgeted: plans once per
root, on the first model that has learned the step into that root (the model's ``obs_seqs``
reach the root's last transition), so the actor's K planning updates are all made on the
model it acts with; after ``cover_wait_s`` without such a model (an experience lost, a
restarted actor; the actor's own budget timeout, by default) it plans on the model it has.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import psutil

from services.agents import make_planner
from services.planner.model_parts import ModelParts
from services.planner.roots import Root, Roots
from shared.config import BusConfig, PlannerConfig
from shared.messages import ModelSnapshot, Observation, Policy
from shared.service import ServiceRuntime, fetch_description
from shared.validation import observation_check

COVER_WAIT_S = 5.0  # the actor's budget_timeout_s default


class PlannerService:
    def __init__(self, cfg: PlannerConfig, env_id: str, run: str, bus: BusConfig,
                 run_dir: str | None, period_s: float,
                 budget_rollouts: int | None = None, cover_wait_s: float = COVER_WAIT_S
                 ) -> None:
        self.cfg = cfg
        self.budget_rollouts = budget_rollouts
        self.cover_wait_s = cover_wait_s
        self.env_id = env_id
        self.run_name = run
        self.period_s = period_s
        self.rt = ServiceRuntime("planner", cfg.id, run, bus, run_dir)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        # A sharded learner's parts, handed on combined once a consistent set has come.
        self._parts = ModelParts(self.rt.metrics.observe)
        self._model: ModelSnapshot | None = None  # newest with a model body, not yet loaded
        self.model_version = -1
        self.experience_seq = -1
        self.experience_seqs: dict[str, int] = {}  # by actor, of the newest model or progress
        self._progress = False
        self._roots = Roots(0)
        self._pairs: list[tuple[np.ndarray, int]] = []  # taken since the loop last looked
        # Real rewards by (global) episode since the loop last looked (for a core that
        # scores its exploration by the episodes' returns, LEO), each observation's once.
        self._rewards: list[tuple[int, float]] = []
        # Budgeted: newest observation, by env, whose step the model has learned.
        self._learned_obs_seqs: dict[str, int] = {}
        self._learned_obs_seq = -1  # that from a learner that reports no env
        self._changed_since_step = False  # a model or progress since the last step
        self.version = 0
        self.latest: Policy | None = None
        self.latest_rows: Policy | None = None

    def start(self) -> bool:
        spec = fetch_description(self.rt, self.env_id)
        if spec is None:
            return False
        self.spec = spec
        self.core = make_planner(spec, self.cfg, self.budget_rollouts)
        self._roots = Roots(int(getattr(self.core, "history", 0)))
        keys = self.rt.bus.keys
        self.policy_pub = self.rt.bus.publisher(keys.policy(self.cfg.id),
                                                drop_when_congested=False)
        self.rt.bus.subscribe(keys.any("model"), ModelSnapshot, self._on_model)
        # Every env of the run: a fleet's actors each plan from their own env's state.
        self.rt.bus.subscribe(keys.env_observation("*"), Observation, self._on_obs,
                              check=observation_check(spec))
        self.rt.bus.queryable(keys.policy(self.cfg.id), self._newest_policies)
        started = time.monotonic()
        for snap in self.rt.bus.get(f"{keys.root}/model/*", ModelSnapshot, timeout_s=2.0):
            self._on_model(snap)  # a restarted planner starts from the newest model
        self.rt.metrics.set("model_fetch_s", round(time.monotonic() - started, 4))
        return True

    def _newest_policies(self, _params: dict[str, str]) -> list[Policy]:
        """For late joiners: the newest full table, then the newest partial rows."""
        return [p for p in (self.latest, self.latest_rows) if p is not None]

    def _on_model(self, snap: ModelSnapshot) -> None:
        combined = self._parts.offer(snap)  # itself, unless it is a shard's part
        if combined is None:
            return
        snap = combined
        with self._lock:
            if snap.version < self.model_version:
                return
            if snap.model is not None and snap.version > self.model_version:
                self._model = snap
                self.model_version = snap.version
            if snap.experience_seq > self.experience_seq:
                self.experience_seq = snap.experience_seq
                self._progress = True
            for actor, seq in snap.experience_seqs.items():
                if seq > self.experience_seqs.get(actor, -1):
                    self.experience_seqs[actor] = seq
                    self._progress = True
            self._learned_obs_seq = max(self._learned_obs_seq, snap.obs_seq)
            for env, seq in snap.obs_seqs.items():
                self._learned_obs_seqs[env] = max(self._learned_obs_seqs.get(env, -1), seq)
        self._wake.set()

    def _on_obs(self, obs: Observation) -> None:
        with self._lock:
            pair, reward = self._roots.observe(obs, time.monotonic())
            if pair is not None:
                self._pairs.append(pair)
            if reward is not None:
                self._rewards.append(reward)
        self._wake.set()

    def _budgeted_root(self) -> Root | None:
        """Budgeted: the root to plan from now, if any (see :meth:`Roots.due`)."""
        if not self.core.has_model:
            return None
        with self._lock:
            due = self._roots.due(self._learned_obs_seqs, self._learned_obs_seq,
                                  self.cover_wait_s, time.monotonic())
        if due is None:
            return None
        root, covered = due
        if not covered:
            self.rt.metrics.inc("plans_without_newest_model")
        return root

    def _root_now(self) -> Root | None:
        with self._lock:
            return self._roots.next_in_turn()

    def run(self) -> None:
        first_policy_logged = False
        while not self.rt.stop.is_set():
            if not getattr(self.core, "busy", False):
                self._wake.wait(self.period_s)
            self._wake.clear()
            with self._lock:
                snap, self._model = self._model, None
                progress, self._progress = self._progress, False
                experience_seq = self.experience_seq
                experience_seqs = dict(self.experience_seqs)
                pairs, self._pairs = self._pairs, []
                rewards, self._rewards = self._rewards, []
            model_changed = False
            if snap is not None:
                try:
                    self.core.load_model(snap.model or {})
                    model_changed = True
                    self.rt.metrics.inc("models_loaded")
                except ValueError as exc:
                    self.rt.bus.reject("invalid_model", str(exc), f"model v{snap.version}")
            changed = model_changed or progress
            if self.budget_rollouts is not None:
                self._changed_since_step |= changed
                with self._lock:
                    self._pairs[:0] = pairs  # kept for the step that plans on them
                    self._rewards[:0] = rewards
                chosen = self._budgeted_root()
                if chosen is None:
                    continue
                with self._lock:
                    pairs, self._pairs = self._pairs, []
                    rewards, self._rewards = self._rewards, []
                changed, self._changed_since_step = self._changed_since_step, False
            else:
                chosen = self._root_now()
            observe_pair = getattr(self.core, "observe_pair", None)
            if observe_pair is not None:
                for state, action in pairs:
                    observe_pair(state, action)
            observe_reward = getattr(self.core, "observe_reward", None)
            if observe_reward is not None:  # before begin_episode: the ended episode's last
                for episode, reward in rewards:
                    observe_reward(episode, reward)
            root, root_seq, root_env, root_changed = None, -1, "", False
            history: tuple[int, ...] = ()
            if chosen is not None:
                root_obs = chosen.obs
                root = np.asarray(root_obs.state, dtype=np.float64)
                root_seq, root_env, history = root_obs.seq, chosen.env_id, chosen.history
                root_changed = root_seq != chosen.seen_seq or len(self._roots.by_env) > 1
                chosen.seen_seq = root_seq
                begin_episode = getattr(self.core, "begin_episode", None)
                if begin_episode is not None:  # a core whose model is drawn per episode
                    with self._lock:
                        episode = self._roots.episode(root_env, root_obs.episode)
                    begin_episode(episode)
            started = time.perf_counter()
            rows = self.core.step(root, root_changed, changed, self.period_s,
                                  history=history)
            self.rt.metrics.observe("step_ms", (time.perf_counter() - started) * 1e3)
            self.rt.metrics.set("updates", self.core.updates)
            for name, value in self.core.table_stats().items():
                self.rt.metrics.set(name, value)
            if rows is None:
                continue
            self.version += 1
            msg = Policy(
                run=self.run_name, planner_id=self.cfg.id, version=self.version,
                model_version=self.model_version, experience_seq=experience_seq,
                experience_seqs=experience_seqs, root_seq=root_seq, root_env=root_env,
                rollouts=rows.rollouts, complete=rows.complete,
                full=rows.full, states=rows.states, q=rows.q, grid=rows.grid, t=time.time(),
            )
            # Kept for late joiners before it goes out, so no query is answered with less
            # than what was already sent.
            if rows.full:
                self.latest, self.latest_rows = msg, None
            else:
                self.latest_rows = msg
            self.policy_pub.put(msg)
            self.rt.metrics.inc("policies_published")
            if not first_policy_logged:
                first_policy_logged = True
                # From the process's birth (imports included) to serving a policy.
                since_start = time.time() - psutil.Process().create_time()
                self.rt.metrics.set("first_policy_s", round(since_start, 3))
                self.rt.log.info("first policy published %.2f s after start (model version %d)",
                                 since_start, self.model_version)


def serve(cfg: PlannerConfig, env_id: str, run: str, bus: BusConfig, run_dir: str | None,
          period_s: float, budget_rollouts: int | None = None,
          cover_wait_s: float = COVER_WAIT_S) -> None:
    service = PlannerService(cfg, env_id, run, bus, run_dir, period_s, budget_rollouts,
                             cover_wait_s)
    try:
        if service.start():
            service.run()
    finally:
        service.rt.close()
