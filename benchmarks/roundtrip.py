"""Observation-to-action round trip over the bus, through a real actor process.

What runs: a zenoh router (``python -m rtmba router``) and rtmba's actor
(``python -m rtmba actor --rollouts 1``, budgeted mode), each its own OS process on a
free loopback port, plus a probe in this script that plays the env and the planner:

- it answers the actor's description query (a 1-D env with ``--states`` states and 4
  actions, lockstep);
- it publishes one full ``Policy`` covering every state it will visit, with
  ``complete=True`` and an ``experience_seq`` far above anything the actor will log, so
  the budgeted actor never waits for planning: it answers each observation as soon as it
  has it;
- it then behaves as a lockstep env: publish an Observation with a new ``seq`` (step k of
  one long episode, ``last_action`` = the previous answer, so the actor also builds,
  logs and publishes an experience for each step as in a real run), wait for the Action
  answering that ``seq``, repeat.

What is measured, per sample: from just before the probe's ``put`` of the encoded
Observation to the moment the probe's subscriber callback receives the Action whose
``seq`` answers it (``time.perf_counter_ns`` in both places, one process, so no clock
skew). That includes the probe -> router -> actor hop, the actor's msgpack decode and
pydantic validation, its experience bookkeeping, the policy lookup and choice, the
Action's encode and publish, and the actor -> router -> probe hop. It excludes the
probe's encoding of the observation (done before the clock starts) and its decoding of
the action (after the clock stops). The first ``--warmup`` samples are dropped.

``--mode realtime`` runs the actor at ``--rate`` Hz instead; its round trip then also
includes waiting for the actor's next tick (up to one period), so it measures the control
rate more than the bus.

Prints one JSON object: median_ms, p99_ms, max_ms, mean_ms, samples, mode, and counts of
fallback actions and timeouts (both should be 0). Every process it starts is reaped.

    PYTHONPATH=. python benchmarks/roundtrip.py --samples 2000
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from shared.codec import encode  # noqa: E402
from shared.description import EnvSpec, FeatureSpec  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import Description, Observation, Policy  # noqa: E402

NUM_ACTIONS = 4
POLICY_VERSION = 7


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_listening(port: int, timeout_s: float = 15.0) -> None:
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"the router did not listen on port {port} within {timeout_s:g} s")


class Probe:
    """The env (and a stand-in planner) of the measurement."""

    def __init__(self, session: zenoh.Session, run: str, states: int) -> None:
        self.keys = Keys(run)
        self.run = run
        self.states = states
        spec = EnvSpec(name="roundtrip-probe", num_actions=NUM_ACTIONS,
                       features=(FeatureSpec(name="x", min=0, max=states - 1),),
                       reward_min=0.0, reward_max=1.0, stochastic=False)
        self.description = encode(
            Description(run=run, env_id="env0", spec=spec, mode="lockstep").model_dump())
        rng = np.random.default_rng(0)
        self.policy = encode(Policy(
            run=run, planner_id="probe", version=POLICY_VERSION, model_version=1,
            experience_seq=1 << 62, complete=True, full=True, rollouts=1,
            states=np.arange(states, dtype=np.float64)[:, None],
            q=rng.random((states, NUM_ACTIONS)),
        ).model_dump())
        self.cond = threading.Condition()
        self.answers: dict[int, tuple[int, dict]] = {}  # seq -> (arrival ns, action)
        self.described = threading.Event()
        self.obs_pub = session.declare_publisher(
            self.keys.env_observation("env0"), congestion_control=zenoh.CongestionControl.BLOCK)
        self.policy_pub = session.declare_publisher(self.keys.policy("probe"))
        self.handles = [
            self.obs_pub, self.policy_pub,
            session.declare_subscriber(self.keys.env_action("env0"), self._on_action),
            session.declare_queryable(self.keys.env_description("env0"), self._on_query),
        ]

    def _on_query(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, self.description)
        self.described.set()

    def _on_action(self, sample: zenoh.Sample) -> None:
        arrived = time.perf_counter_ns()  # first thing: the clock stops here
        msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        with self.cond:
            self.answers[int(msg["seq"])] = (arrived, msg)
            self.cond.notify_all()

    def observation(self, seq: int, step: int, last_action: int | None) -> bytes:
        return encode(Observation(
            run=self.run, env_id="env0", seq=seq, episode=0, step=step,
            state=[float(step % self.states)], reward=0.0, last_action=last_action,
            t=time.time(),
        ).model_dump())

    def wait_answer(self, seq: int, timeout_s: float) -> tuple[int, dict] | None:
        give_up = time.monotonic() + timeout_s
        with self.cond:
            while seq not in self.answers:
                remaining = give_up - time.monotonic()
                if remaining <= 0:
                    return None
                self.cond.wait(remaining)
            return self.answers.pop(seq)

    def close(self) -> None:
        for h in reversed(self.handles):
            h.undeclare()


def measure(probe: Probe, samples: int, warmup: int, timeout_s: float) -> dict:
    # Handshake: until the actor answers seq 0 from our policy, keep offering both (the
    # actor subscribes only after it has read the description).
    if not probe.described.wait(30):
        raise RuntimeError("the actor never asked for the env description")
    seq, step = 0, 0
    first = probe.observation(seq, step, None)
    give_up = time.monotonic() + 30
    answer = None
    while answer is None:
        if time.monotonic() > give_up:
            raise RuntimeError("the actor did not answer the first observation within 30 s")
        probe.policy_pub.put(probe.policy)
        probe.obs_pub.put(first)
        answer = probe.wait_answer(seq, 0.2)
    last_action = int(answer[1]["action"])

    times_ms: list[float] = []
    fallbacks = timeouts = 0
    for i in range(warmup + samples):
        seq += 1
        step += 1
        payload = probe.observation(seq, step, last_action)
        sent = time.perf_counter_ns()
        probe.obs_pub.put(payload)
        got = probe.wait_answer(seq, timeout_s)
        while got is None:  # lost (should not happen): re-publish, as a lockstep env does
            timeouts += 1
            probe.obs_pub.put(payload)
            got = probe.wait_answer(seq, timeout_s)
        arrived, action = got
        last_action = int(action["action"])
        if i < warmup:
            continue
        if action.get("fallback") or action.get("policy_version") != POLICY_VERSION:
            fallbacks += 1
        times_ms.append((arrived - sent) / 1e6)
    ordered = sorted(times_ms)
    p99_index = min(len(ordered) - 1, int(np.ceil(0.99 * len(ordered))) - 1)
    return {
        "median_ms": round(statistics.median(ordered), 4),
        "p99_ms": round(ordered[p99_index], 4),
        "max_ms": round(ordered[-1], 4),
        "mean_ms": round(statistics.fmean(ordered), 4),
        "samples": len(ordered),
        "fallback_actions": fallbacks,
        "timeouts": timeouts,
    }


def reap(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM each process group, wait, then SIGKILL what is left."""
    for proc in reversed(procs):
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 8
    for proc in reversed(procs):
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=5)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=2000)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--states", type=int, default=16, help="distinct states the probe visits")
    p.add_argument("--mode", choices=["budgeted", "realtime"], default="budgeted")
    p.add_argument("--rate", type=float, default=100.0, help="realtime mode: actor rate (Hz)")
    p.add_argument("--timeout", type=float, default=2.0, help="per-sample wait (s)")
    args = p.parse_args(argv)

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run = f"roundtrip-{os.getpid()}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    procs: list[subprocess.Popen[bytes]] = []
    session = None
    probe = None
    with tempfile.TemporaryDirectory(prefix="rtmba-roundtrip-") as tmp:
        logs = Path(tmp)

        def start(name: str, *cmd: str) -> None:
            with (logs / f"{name}.log").open("wb") as log:
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "rtmba", *cmd], stdout=log, stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL, env=env, cwd=REPO, start_new_session=True))

        try:
            start("router", "router", "--listen", endpoint)
            wait_listening(port)
            conf = zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
            conf.insert_json5("scouting/multicast/enabled", "false")
            session = zenoh.open(conf)
            probe = Probe(session, run, args.states)
            timing = (["--rollouts", "1"] if args.mode == "budgeted"
                      else ["--rate", str(args.rate)])
            start("actor", "actor", "--connect", endpoint, "--run", run, *timing)
            result = measure(probe, args.samples, args.warmup, args.timeout)
        except Exception:
            for log in sorted(logs.glob("*.log")):
                print(f"--- {log.name}\n{log.read_text()[-2000:]}", file=sys.stderr)
            raise
        finally:
            if probe is not None:
                probe.close()
            if session is not None:
                session.close()
            reap(procs)
    mode = ("budgeted (actor --rollouts 1, complete policy)" if args.mode == "budgeted"
            else f"realtime (actor --rate {args.rate:g})")
    print(json.dumps({**result, "mode": mode}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
