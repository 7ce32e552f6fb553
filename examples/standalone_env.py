#!/usr/bin/env python3
"""A complete rtmba env publisher that uses nothing of rtmba: only zenoh, msgpack and
the standard library. Port it to C++, Rust or anything else with a zenoh binding.

The task is a 1-D corridor of ``--length`` cells. Each episode starts in cell 0; the goal
is the last cell. Actions: 0 = left, 1 = stay, 2 = right (walls at both ends). Every step
costs -1, the step that reaches the goal earns +10 instead and ends the episode
(``terminated``); an episode that reaches ``--max-steps`` steps ends ``truncated``.

It is served in lockstep mode, as docs/protocol.md describes:

- it answers queries on ``rtmba/<run>/env/<id>/description`` (and publishes the
  description once at start);
- it publishes each observation on ``rtmba/<run>/env/<id>/observation`` with a new
  ``seq`` and waits for the action on ``rtmba/<run>/env/<id>/action`` whose ``seq``
  answers it; if none comes within ``--timeout`` seconds it publishes the same
  observation again (same seq), so an actor that started late or restarted catches up;
- it holds a liveliness token on ``rtmba/<run>/health/env/<id>``;
- it checks every action it receives and counts the bad ones by reason.

It prints each episode's return and, after ``--episodes`` episodes, one ``summary`` line
of JSON, then exits. Start a router and rtmba's actor, learner and planner with the same
``--run`` name, e.g.::

    python -m rtmba router --listen tcp/127.0.0.1:7447
    python examples/standalone_env.py --connect tcp/127.0.0.1:7447 --run demo --episodes 20
    python -m rtmba learner --connect tcp/127.0.0.1:7447 --run demo --agent rmax
    python -m rtmba planner --connect tcp/127.0.0.1:7447 --run demo --algorithm value_iteration
    python -m rtmba actor --connect tcp/127.0.0.1:7447 --run demo --rollouts 1
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import sys
import threading
import time
from collections import Counter

import msgpack
import zenoh

SCHEMA_VERSION = 1  # the "v" of every message; anything else is rejected
MAX_ACTION_BYTES = 64 * 1024  # an action is ~150 bytes; refuse anything absurd
NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")  # run names and ids become key chunks

LEFT, STAY, RIGHT = 0, 1, 2
GOAL_REWARD, STEP_REWARD = 10.0, -1.0


class Corridor:
    """The environment itself: no bus in here."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.pos = 0

    def reset(self) -> list[float]:
        self.pos = 0
        return [float(self.pos)]

    def step(self, action: int) -> tuple[list[float], float, bool]:
        """(next state, reward, terminated)."""
        move = {LEFT: -1, STAY: 0, RIGHT: 1}[action]
        self.pos = min(max(self.pos + move, 0), self.length - 1)
        if self.pos == self.length - 1:
            return [float(self.pos)], GOAL_REWARD, True
        return [float(self.pos)], STEP_REWARD, False


def description(run: str, env_id: str, length: int, max_steps: int) -> dict:
    """The message every service asks for before it does anything."""
    return {
        "v": SCHEMA_VERSION, "kind": "description", "run": run, "env_id": env_id,
        "spec": {
            "name": "corridor",
            "num_actions": 3,
            "action_names": ["left", "stay", "right"],
            "features": [{"name": "x", "min": 0.0, "max": float(length - 1), "discrete": True}],
            "reward_min": STEP_REWARD,
            "reward_max": GOAL_REWARD,
            "stochastic": False,
            "episodic": True,
        },
        "max_steps": max_steps,
        "mode": "lockstep",
        "rate_hz": None,
    }


def is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def parse_action(payload: bytes, run: str, num_actions: int) -> tuple[dict | None, str]:
    """(action message, "") or (None, reason it is rejected)."""
    if len(payload) > MAX_ACTION_BYTES:
        return None, "too_large"
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True,
                              max_bin_len=MAX_ACTION_BYTES, max_str_len=MAX_ACTION_BYTES)
    except Exception:  # msgpack raises many types for garbage
        return None, "malformed"
    if not isinstance(msg, dict):
        return None, "wrong_kind"
    if msg.get("v") != SCHEMA_VERSION:
        return None, "wrong_schema_version"
    if msg.get("kind") != "action":
        return None, "wrong_kind"
    if msg.get("run") != run:
        return None, "wrong_run"
    seq, action = msg.get("seq"), msg.get("action")
    if not (is_int(seq) and seq >= 0 and is_int(action) and isinstance(msg.get("actor_id"), str)):
        return None, "invalid"
    if not 0 <= action < num_actions:
        return None, "out_of_range_action"
    return msg, ""


class LockstepEnv:
    """Publishes observations and steps on the action that answers the current one."""

    def __init__(self, session: zenoh.Session, args: argparse.Namespace) -> None:
        self.args = args
        self.env = Corridor(args.length)
        self.num_actions = 3
        root = f"rtmba/{args.run}/env/{args.id}"
        self.stop = threading.Event()
        self.cond = threading.Condition()
        self.latest: dict | None = None  # newest valid action
        self.rejected: Counter[str] = Counter()
        self.republished = 0
        self.seq = args.first_seq
        self.desc = msgpack.packb(description(args.run, args.id, args.length, args.max_steps))
        # Observations must not be dropped: block (briefly) rather than lose one.
        self.obs_pub = session.declare_publisher(
            f"{root}/observation", congestion_control=zenoh.CongestionControl.BLOCK)
        self.handles = [
            self.obs_pub,
            session.declare_subscriber(f"{root}/action", self.on_action),
            session.declare_queryable(f"{root}/description", self.on_description_query),
            session.liveliness().declare_token(f"rtmba/{args.run}/health/env/{args.id}"),
        ]
        session.put(f"{root}/description", self.desc)

    # -- zenoh callbacks (zenoh's threads: never raise, never block long) --------------

    def on_description_query(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, self.desc)

    def on_action(self, sample: zenoh.Sample) -> None:
        msg, reason = parse_action(sample.payload.to_bytes(), self.args.run, self.num_actions)
        with self.cond:
            if msg is None:
                self.rejected[reason] += 1
                return
            if self.latest is not None and msg["seq"] < self.latest["seq"]:
                self.rejected["out_of_order"] += 1
                return
            self.latest = msg
            self.cond.notify_all()

    # -- the loop --------------------------------------------------------------------

    def publish(self, episode: int, step: int, state: list[float], reward: float,
                terminated: bool, truncated: bool, last_action: int | None) -> bytes:
        """One observation. ``reward`` and ``last_action`` belong to the step that led
        here: at step 0 they are 0.0 and None."""
        payload = msgpack.packb({
            "v": SCHEMA_VERSION, "kind": "observation", "run": self.args.run,
            "env_id": self.args.id, "seq": self.seq, "episode": episode, "step": step,
            "state": state, "reward": reward, "terminated": terminated,
            "truncated": truncated, "last_action": last_action, "t": time.time(),
        })
        self.obs_pub.put(payload)
        return payload

    def wait_action(self, seq: int, payload: bytes) -> int | None:
        """The action answering ``seq``; re-publish the observation on each timeout."""
        while not self.stop.is_set():
            deadline = time.monotonic() + self.args.timeout
            with self.cond:
                while True:
                    if self.latest is not None and self.latest["seq"] == seq:
                        return int(self.latest["action"])
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self.stop.is_set():
                        break
                    self.cond.wait(min(remaining, 0.2))
            if not self.stop.is_set():
                self.republished += 1
                self.obs_pub.put(payload)  # same seq: the actor answers it the same way
        return None

    def run(self) -> list[dict]:
        episodes: list[dict] = []
        while len(episodes) < self.args.episodes and not self.stop.is_set():
            episode = len(episodes)
            state = self.env.reset()
            payload = self.publish(episode, 0, state, 0.0, False, False, None)
            ret, step, terminated, truncated = 0.0, 0, False, False
            while not (terminated or truncated):
                action = self.wait_action(self.seq, payload)
                if action is None:
                    return episodes  # stopped by a signal
                state, reward, terminated = self.env.step(action)
                step += 1
                ret += reward
                truncated = step >= self.args.max_steps and not terminated
                self.seq += 1
                payload = self.publish(episode, step, state, reward, terminated, truncated,
                                       action)
            # The final observation needs no answer; the next episode gets a new seq.
            self.seq += 1
            episodes.append({"return": ret, "steps": step, "goal": terminated})
            print(f"episode {episode + 1}: return {ret:g} in {step} steps"
                  f" ({'goal' if terminated else 'step cap'})", flush=True)
        return episodes

    def close(self) -> None:
        for handle in reversed(self.handles):
            handle.undeclare()


def open_session(endpoints: list[str]) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("connect/timeout_ms", "10000")  # the router may start a moment later
    conf.insert_json5("scouting/multicast/enabled", "false")  # explicit endpoints only
    return zenoh.open(conf)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                   help="router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--run", required=True, metavar="NAME", help="run name (key prefix)")
    p.add_argument("--episodes", type=int, default=10, help="stop after this many")
    p.add_argument("--id", default="env0", help="env id (the actor's --env-id)")
    p.add_argument("--length", type=int, default=6, help="corridor cells (>= 2)")
    p.add_argument("--max-steps", type=int, default=50, help="per-episode step cap")
    p.add_argument("--timeout", type=float, default=1.0,
                   help="seconds without an action before the observation is re-published")
    p.add_argument("--first-seq", type=int, default=0,
                   help="seq of the first observation (continue above the last one after a"
                        " restart, or running actors drop the new ones as out of order)")
    args = p.parse_args(argv)
    for what, name in (("--run", args.run), ("--id", args.id)):
        if not NAME.match(name):
            p.error(f"{what} {name!r}: 1-64 letters, digits, '_', '-' or '.'")
    if args.length < 2 or args.max_steps < 1 or args.episodes < 1 or args.timeout <= 0:
        p.error("--length >= 2, --max-steps >= 1, --episodes >= 1 and --timeout > 0")

    session = open_session(args.connect)
    server = LockstepEnv(session, args)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop.set())
    try:
        episodes = server.run()
        time.sleep(0.3)  # let the last observation leave before the session closes
    finally:
        server.close()
        session.close()
    print("summary " + json.dumps({
        "episodes": len(episodes),
        "returns": [e["return"] for e in episodes],
        "steps": [e["steps"] for e in episodes],
        "goals": sum(e["goal"] for e in episodes),
        "republished": server.republished,
        "rejected": dict(server.rejected),
    }), flush=True)
    return 0 if len(episodes) == args.episodes else 1


if __name__ == "__main__":
    sys.exit(main())
