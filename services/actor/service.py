"""Actor service: wires the control loop to the bus. No decisions are made here."""

from __future__ import annotations

import gc
import os
import time
from pathlib import Path
from typing import Any

from services.actor.clock import apply_priority
from services.actor.experience_sender import ExperienceSender
from services.actor.loop import ActorLoop
from shared.bus import Rejected, parse_message
from shared.codec import encode
from shared.config import ActorConfig, BusConfig
from shared.experience_log import ExperienceLog
from shared.messages import Observation, Policy, experience_batch_wire
from shared.service import ServiceRuntime, fetch_description
from shared.validation import observation_check, policy_check

# Experiences in one reply to a range query (a learner's gap): it asks again for the rest.
# A learner far behind asked for its whole backlog, tens of MB decoded at once in the
# actor and again in the learner.
RANGE_REPLY_LIMIT = 2_000


def _remember(path: Path, obs: Observation) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(encode(obs.model_dump()))
    os.replace(tmp, path)


def _recall(path: Path, run: str, env_id: str, log: ExperienceLog) -> Observation | None:
    """The last observation seen before a restart: the remembered episode start, or the
    state the last logged experience ended in, whichever came later."""
    remembered = None
    if path.exists():
        try:
            remembered = parse_message(path.read_bytes(), Observation, run)
        except Rejected:
            remembered = None
    last = log.range(log.next_seq - 1, log.next_seq - 1) if log.next_seq else []
    if not last:
        return remembered
    r = last[0]
    ended = Observation(run=run, env_id=env_id, seq=0, episode=r["episode"],
                        step=r["step"] + 1, state=r["s2"], reward=r["r"],
                        terminated=r["terminal"], truncated=r["truncated"],
                        last_action=r["a"])
    if remembered is not None and (remembered.episode, remembered.step) > (ended.episode,
                                                                           ended.step):
        return remembered
    return ended


def serve(cfg: ActorConfig, run: str, bus: BusConfig, run_dir: str | None) -> None:
    # With a backup ticker each ticker pins itself (to different CPUs); the process,
    # and with it the bus's threads, stays free to run anywhere.
    pin = None if cfg.backup_ticker and cfg.rollouts is None else cfg.cpu
    priority = apply_priority(cfg.nice, pin, cfg.realtime_priority)
    rt = ServiceRuntime("actor", cfg.id, run, bus, run_dir)
    try:
        rt.log.info("priority: %s", ", ".join(priority) or "default")
        spec = fetch_description(rt, cfg.env_id)
        if spec is None:
            if not rt.stop.is_set():
                rt.log.error("env %s did not describe itself within 60 s", cfg.env_id)
                raise SystemExit(3)
            return
        state_dir = rt.state_dir()
        log = ExperienceLog(state_dir / "experiences.log" if state_dir else None,
                            memory=cfg.log_memory)
        keys = rt.bus.keys
        action_pub = rt.bus.publisher(keys.env_action(cfg.env_id), realtime=True)
        exp_pub = rt.bus.publisher(keys.experience(cfg.id))

        def publish_experiences(records: list[dict[str, Any]]) -> None:
            exp_pub.put(experience_batch_wire(run, cfg.id, cfg.id, cfg.env_id, records))
            rt.metrics.inc("experience_messages")
            rt.metrics.inc("experiences_sent", len(records))

        # Budgeted mode waits for a model that includes the newest experience: no batching.
        sender = ExperienceSender(publish_experiences,
                                  0.0 if cfg.rollouts else cfg.experience_interval_s)

        last_path = state_dir / "last_observation.msgpack" if state_dir else None
        loop = ActorLoop(cfg, run, spec.num_actions, log, rt.metrics, action_pub.put,
                         sender, rt.stop.event,
                         remember=(lambda o: _remember(last_path, o)) if last_path else None,
                         last_seen=_recall(last_path, run, cfg.env_id, log)
                         if last_path else None)
        rt.bus.subscribe(keys.env_observation(cfg.env_id), Observation, loop.on_observation,
                         check=observation_check(spec))
        rt.bus.subscribe(keys.any("policy"), Policy, loop.on_policy, check=policy_check(spec))

        def answer_range(params: dict[str, str]) -> list[dict[str, Any]]:
            first = int(params.get("from", "0"))
            last = int(params.get("to", str(log.next_seq - 1)))
            records = log.range(first, last, limit=RANGE_REPLY_LIMIT)
            # Its wire form directly: this runs on a bus thread beside the actor's ticks.
            return [experience_batch_wire(run, cfg.id, cfg.id, cfg.env_id, records)]

        rt.bus.queryable(keys.experience_log(cfg.id), answer_range)

        def policy_age() -> None:
            if loop.table.received_at:
                rt.metrics.set("policy_age_s", round(time.monotonic() - loop.table.received_at, 3))
            rt.metrics.set("experience_log_size", log.next_seq)

        rt.extra_metrics.append(policy_age)
        mode = f"budgeted, {cfg.rollouts} planning updates" if cfg.rollouts else f"{cfg.rate_hz} Hz"
        rt.log.info("acting on %s (%s); experience log at seq %d", cfg.env_id, mode, log.next_seq)
        # Collector pauses are the largest source of jitter: freeze what exists now and
        # collect young objects rarely.
        gc.collect()
        gc.freeze()
        gc.set_threshold(50_000, 50, 100)
        # A late joiner asks for the newest policies instead of waiting for the next one.
        for policy in rt.bus.get(f"{keys.root}/policy/*", Policy, timeout_s=1.0,
                                 check=policy_check(spec)):
            loop.on_policy(policy, backfill=True)
        if not loop.wait_for_first_policy() and not rt.stop.is_set():
            rt.log.warning("no policy after %.0f s; starting with fallback actions",
                           cfg.wait_for_policy_s)
        loop.run_forever()
        sender.flush()
        log.close()
    finally:
        rt.close()
