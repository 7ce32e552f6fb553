"""Learner service: absorbs experiences in batches, publishes versioned model snapshots.

Each update absorbs what arrived since the last one, up to about TAKE_AT_MOST experiences.
It never loses an experience: it keeps, per actor, the highest seq learned with no gap
before it; anything after a gap waits while the missing range is fetched from that
actor's experience log. Its memory stays flat however far it falls behind: it holds at
most INBOX_AT_MOST_BYTES of batches and AHEAD_AT_MOST experiences per actor past the
newest it learned, drops the rest where it arrives (``inbox_dropped``, ``deferred``) and
reads them back from the actors' logs, in order, as it catches up. Learned experiences are
checkpointed to the run directory, and a restarted learner replays them, then asks the
actors for what it missed meanwhile.
"""

from __future__ import annotations

import json
import threading
import time
from collections import defaultdict, deque
from pathlib import Path
from typing import Any

import numpy as np

from services.agents import make_learner
from services.learner.agents import absorb, publishes_policy
from shared.config import BusConfig, LearnerConfig
from shared.description import EnvSpec
from shared.experience_log import ExperienceLog
from shared.keys import valid_name
from shared.messages import Experience, ExperienceBatch, ModelSnapshot, Observation, Policy
from shared.service import ServiceRuntime, fetch_description
from shared.transition import Transition
from shared.validation import (
    SEED_SOURCE,
    experience_batch_check,
    experience_check,
    experience_to_transition,
    observation_check,
)

GAP_RETRY_S = 0.5
# The most experiences one update takes from the inbox: a learner far behind learns its
# backlog in steps (publishing a model after each) and decodes only what it learns next.
TAKE_AT_MOST = 1000
# What a learner behind its actors holds, at most: batches still encoded (about 220 bytes an
# experience on Taxi) and experiences decoded past each actor's newest learned one. The
# actors' logs keep everything, so what is dropped beyond is read back later.
INBOX_AT_MOST_BYTES = 2**20  # a burst of some 4,000 Taxi experiences
AHEAD_AT_MOST = 2 * TAKE_AT_MOST
TOUCHED_EVERY_S = 0.2


class LearnerService:
    def __init__(self, cfg: LearnerConfig, env_id: str, run: str, bus: BusConfig,
                 run_dir: str | None) -> None:
        self.cfg = cfg
        self.env_id = env_id
        self.rt = ServiceRuntime("learner", cfg.id, run, bus, run_dir)
        self.run_name = run
        # Experience batches as they arrived, still encoded: a learner that falls behind
        # holds its backlog at about 220 bytes an experience, not 1.5 KB decoded.
        self._queue: deque[tuple[bytes, str]] = deque()
        self._queued_bytes = 0
        self._qlock = threading.Lock()
        # Actors some of whose experiences were dropped: read from their logs in order.
        self._behind: set[str] = set()
        self._wake = threading.Event()
        self.contiguous: dict[str, int] = defaultdict(lambda: -1)
        self.pending: dict[str, dict[int, Experience]] = defaultdict(dict)
        self._gap_asked: dict[str, float] = {}
        self.version = 0
        self.obs_seq = -1  # the newest env observation whose transition is learned
        self.obs_seqs: dict[str, int] = {}  # that, by env (a fleet has several)
        self.latest: ModelSnapshot | None = None

    # -- start -------------------------------------------------------------------------

    def start(self) -> bool:
        spec = fetch_description(self.rt, self.env_id)
        if spec is None:
            return False
        self.spec = spec
        self.agent = make_learner(spec, self.cfg)
        # A shard's snapshots say which part of the model they carry.
        self.part: dict[str, Any] = {} if self.cfg.shards == 1 else {
            "shard": self.cfg.shard, "shards": self.cfg.shards,
            "outputs": list(self.agent.part_outputs)}
        state_dir = self.rt.state_dir()
        self.version_path: Path | None = state_dir / "version.json" if state_dir else None
        self.checkpoint = ExperienceLog(state_dir / "learned.log" if state_dir else None,
                                        memory=1000)
        restored = self._restore()
        keys = self.rt.bus.keys
        self.policy_mode = publishes_policy(self.agent)
        if self.policy_mode:
            self._start_policy_mode(spec)
        self.model_pub = self.rt.bus.publisher(keys.model(self.cfg.id), drop_when_congested=False)
        self._batch_check = experience_batch_check(spec)
        self.rt.bus.subscribe_encoded(keys.any("experience"), self._on_experiences)
        self.rt.bus.queryable(keys.model(self.cfg.id),
                              lambda _p: [self.latest] if self.latest else [])
        if not restored:
            self._learn_seeds()
        if not self.policy_mode:
            self._publish(changed=True)
        return True

    # -- model-free agents: the learner is also the planner ---------------------------

    def _start_policy_mode(self, spec: EnvSpec) -> None:
        keys = self.rt.bus.keys
        # Each env's newest live observation (a fleet's actors each need their state's row).
        self._roots: dict[str, Observation] = {}
        self._root_answered: dict[str, int] = {}
        self._touched_sent = 0.0
        self.policy_version = 0
        self.latest_policy: Policy | None = None
        self.policy_pub = self.rt.bus.publisher(keys.policy(self.cfg.id),
                                                drop_when_congested=False)
        self.rt.bus.subscribe(keys.env_observation("*"), Observation, self._on_root,
                              check=observation_check(spec))
        self.rt.bus.queryable(keys.policy(self.cfg.id),
                              lambda _p: [self.latest_policy] if self.latest_policy else [])

    def _on_root(self, obs: Observation) -> None:
        if not (obs.terminated or obs.truncated):
            self._roots[obs.env_id] = obs
            self._wake.set()

    def _publish_policy(self, learned: bool) -> None:
        states = np.zeros((0, self.spec.dim))
        now = time.monotonic()
        # Changed rows go out at most every TOUCHED_EVERY_S (Dyna changes ~1000 a step);
        # the current state's row goes out every time.
        if learned and now - self._touched_sent >= TOUCHED_EVERY_S:
            states = self.agent.touched_states()
            self._touched_sent = now
        answered = [root for env, root in list(self._roots.items())
                    if learned or root.seq != self._root_answered.get(env)]
        for root in answered:
            states = np.vstack([states, np.asarray(root.state, dtype=np.float64)[None, :]])
            self._root_answered[root.env_id] = root.seq
        if len(states) == 0:
            return
        self.policy_version += 1
        self.latest_policy = Policy(
            run=self.run_name, planner_id=self.cfg.id, version=self.policy_version,
            model_version=self.policy_version, experience_seq=max(self.contiguous.values(),
                                                                  default=-1),
            experience_seqs=self._experience_seqs(),
            root_seq=answered[0].seq if len(answered) == 1 else -1,
            root_env=answered[0].env_id if len(answered) == 1 else "", rollouts=1, complete=True,
            states=states, q=self.agent.q_values(states), t=time.time(),
        )
        self.policy_pub.put(self.latest_policy)
        self.rt.metrics.inc("policies_published")

    def _restore(self) -> bool:
        if self.checkpoint.next_seq == 0:
            return False
        records = self.checkpoint.range(0, self.checkpoint.next_seq - 1,
                                        limit=self.checkpoint.next_seq)
        batch = []
        for r in records:
            if r["actor_id"] != SEED_SOURCE:
                self.contiguous[r["actor_id"]] = max(self.contiguous[r["actor_id"]], r["aseq"])
            batch.append(experience_to_transition(r))
            self._saw_obs(str(r.get("env_id") or self.env_id), int(r.get("obs_seq", -1)))
        absorb(self.agent, batch)
        if self.version_path is not None and self.version_path.exists():
            self.version = int(json.loads(self.version_path.read_text())["version"])
        self.rt.metrics.counters["learned"] = len(batch)
        self.rt.log.info("restored %d experiences from the checkpoint (model version %d)",
                         len(batch), self.version)
        return True

    def _learn_seeds(self) -> None:
        replies = self.rt.bus.get(self.rt.bus.keys.env_seeds(self.env_id), ExperienceBatch,
                                  timeout_s=2.0)
        seeds = [e for batch in replies for e in batch.experiences]
        if seeds:
            check = experience_check(self.spec)
            good = [e for e in seeds if check(e) is None]
            self._learn([(e, SEED_SOURCE, i) for i, e in enumerate(good)])
            self.rt.metrics.inc("seed_experiences", len(good))
            self.rt.log.info("trained on %d seed experiences", len(good))

    # -- input -------------------------------------------------------------------------

    def _on_experiences(self, payload: bytes, key: str) -> None:
        with self._qlock:
            if self._queued_bytes + len(payload) > INBOX_AT_MOST_BYTES:
                self.rt.metrics.inc("inbox_dropped")
                actor = key.rsplit("/", 1)[-1]
                if actor in self.contiguous:  # a known actor: read it back from its log
                    self._behind.add(actor)
                return
            self._queue.append((payload, key))
            self._queued_bytes += len(payload)
        self._wake.set()

    def _arrived(self) -> list[Experience]:
        """The oldest queued batches' experiences, up to about TAKE_AT_MOST, each batch
        validated now (a bad one counted and dropped as it would be on arrival); the rest
        stay queued, encoded, for the next update."""
        out: list[Experience] = []
        while len(out) < TAKE_AT_MOST:
            with self._qlock:
                if not self._queue:
                    break
                payload, key = self._queue.popleft()
                self._queued_bytes -= len(payload)
            if key.rsplit("/", 1)[-1] in self._behind:  # read from its log in order instead
                self.rt.metrics.inc("deferred_batches")
                continue
            batch = self.rt.bus.accept(payload, key, ExperienceBatch, self._batch_check)
            if batch is not None:
                out.extend(batch.experiences)
        with self._qlock:
            if self._queue:
                self._wake.set()  # more to learn: the next update starts at once
        return out

    # -- one update --------------------------------------------------------------------

    def _collect(self) -> list[tuple[Experience, str, int]]:
        for exp in self._arrived():
            actor = exp.actor_id
            if exp.seq <= self.contiguous[actor] or exp.seq in self.pending[actor]:
                self.rt.metrics.inc("rejected.duplicate")
                continue
            if exp.seq > self.contiguous[actor] + AHEAD_AT_MOST:
                self.rt.metrics.inc("deferred")  # held by the actor's log until we get there
                self._behind.add(actor)
                continue
            self.pending[actor][exp.seq] = exp
        ready = []
        for actor, waiting in self.pending.items():
            nxt = self.contiguous[actor] + 1
            while nxt in waiting:
                ready.append((waiting.pop(nxt), actor, nxt))
                nxt += 1
            self.contiguous[actor] = nxt - 1
            if waiting:
                self._ask_for_gap(actor, nxt, min(waiting) - 1)
        for actor in list(self._behind):
            if not self.pending[actor]:  # else its gap's query reads on
                nxt = self.contiguous[actor] + 1
                got = self._ask_for_gap(actor, nxt, nxt + AHEAD_AT_MOST - 1)
                if got is not None and got < AHEAD_AT_MOST:
                    self._behind.discard(actor)  # its log holds no more: live batches again
        return ready

    def _ask_for_gap(self, actor: str, first: int, last: int) -> int | None:
        """Ask ``actor``'s log for its experiences ``first``..``last``; how many came (None:
        asked too recently)."""
        now = time.monotonic()
        if now - self._gap_asked.get(actor, 0.0) < GAP_RETRY_S:
            return None
        self._gap_asked[actor] = now
        self.rt.metrics.inc("gap_queries")
        selector = f"{self.rt.bus.keys.experience_log(actor)}?from={first};to={last}"
        check = experience_check(self.spec)
        got = 0
        for batch in self.rt.bus.get(selector, ExperienceBatch, timeout_s=2.0):
            for exp in batch.experiences:
                if exp.actor_id == actor and check(exp) is None and first <= exp.seq <= last:
                    self.pending[actor].setdefault(exp.seq, exp)
                    self.rt.metrics.inc("gap_recovered")
                    got += 1
        self._wake.set()
        return got

    def _ask_for_missed(self) -> None:
        """After a restart: everything each known actor logged past our checkpoint."""
        for actor, seq in list(self.contiguous.items()):
            self._gap_asked.pop(actor, None)
            self._ask_for_gap(actor, seq + 1, 1 << 62)

    def _learn(self, items: list[tuple[Experience, str, int]]) -> bool:
        batch: list[Transition] = []
        for exp, actor, aseq in items:
            batch.append(experience_to_transition(exp))
            self.checkpoint.append({
                "seq": self.checkpoint.next_seq, "actor_id": actor, "aseq": aseq,
                "s": exp.s, "a": exp.a, "r": exp.r, "s2": exp.s2, "terminal": exp.terminal,
                "truncated": exp.truncated, "obs_seq": exp.obs_seq,
                "env_id": exp.env_id or self.env_id,
            })
        started = time.perf_counter()
        changed = absorb(self.agent, batch)
        for exp, _, _ in items:
            self._saw_obs(exp.env_id or self.env_id, exp.obs_seq)
        self.rt.metrics.observe("update_ms", (time.perf_counter() - started) * 1e3)
        self.rt.metrics.inc("learned", len(batch))
        self.rt.metrics.inc("updates")
        return changed

    def _saw_obs(self, env_id: str, obs_seq: int) -> None:
        if obs_seq < 0:
            return
        self.obs_seq = max(self.obs_seq, obs_seq)
        self.obs_seqs[env_id] = max(self.obs_seqs.get(env_id, -1), obs_seq)

    def _experience_seqs(self) -> dict[str, int]:
        # Ids that are no key chunk cannot travel in a snapshot (their experiences still
        # count in experience_seq).
        return {a: s for a, s in self.contiguous.items() if a != SEED_SOURCE and valid_name(a)}

    def _publish(self, changed: bool) -> None:
        seq = max(self.contiguous.values(), default=-1)
        seqs, obs_seqs = self._experience_seqs(), dict(self.obs_seqs)
        learned = int(self.rt.metrics.get("learned"))
        if changed:
            self.version += 1
            self.latest = ModelSnapshot(
                run=self.run_name, learner_id=self.cfg.id, agent=self.agent.name,
                version=self.version, experience_seq=seq, learned=learned,
                obs_seq=self.obs_seq, experience_seqs=seqs, obs_seqs=obs_seqs,
                model=self.agent.snapshot(), t=time.time(), **self.part,
            )
            self.model_pub.put(self.latest)
            self.rt.metrics.inc("model_versions")
            if self.version_path is not None:
                self.version_path.write_text(json.dumps({"version": self.version}))
        else:
            self.model_pub.put(ModelSnapshot(
                run=self.run_name, learner_id=self.cfg.id, agent=self.agent.name,
                version=self.version, experience_seq=seq, learned=learned,
                obs_seq=self.obs_seq, experience_seqs=seqs, obs_seqs=obs_seqs, t=time.time(),
                **self.part,
            ))
            if self.latest is not None:
                self.latest.experience_seq = seq
                self.latest.learned = learned
                self.latest.obs_seq = self.obs_seq
                self.latest.experience_seqs = seqs
                self.latest.obs_seqs = obs_seqs

    def run(self) -> None:
        self._ask_for_missed()
        last_check = time.monotonic()
        while not self.rt.stop.is_set():
            self._wake.wait(0.2)
            self._wake.clear()
            ready = self._collect()
            if ready:
                started = time.perf_counter()
                changed = self._learn([r for r in ready])
                if self.policy_mode:
                    self._publish_policy(learned=True)
                else:
                    self._publish(changed)
                self.rt.metrics.observe("publish_ms", (time.perf_counter() - started) * 1e3)
            elif self.policy_mode:
                self._publish_policy(learned=False)
            if time.monotonic() - last_check > 5.0:
                last_check = time.monotonic()
                self._ask_tail()

    def _ask_tail(self) -> None:
        """Experiences published but lost on the way, with nothing after them yet."""
        for actor, seq in list(self.contiguous.items()):
            if not self.pending[actor]:
                self._ask_for_gap(actor, seq + 1, 1 << 62)


def serve(cfg: LearnerConfig, env_id: str, run: str, bus: BusConfig,
          run_dir: str | None) -> None:
    service = LearnerService(cfg, env_id, run, bus, run_dir)
    try:
        if service.start():
            service.rt.log.info("learning %s; model version %d", cfg.agent, service.version)
            service.run()
    finally:
        service.rt.close()
