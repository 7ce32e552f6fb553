"""Garbage on every channel of a live run: rejected, counted by kind, never learned."""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from shared.codec import NDARRAY_EXT, encode
from shared.messages import SCHEMA_VERSION
from tests.integration.conftest import Processes, read_episodes, read_json, rtmba_cmd, wait_for


def _session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _obs(run: str, **over: object) -> dict:
    msg = {"v": SCHEMA_VERSION, "kind": "observation", "run": run, "env_id": "env0",
           "seq": 10**9, "episode": 0, "step": 1, "state": [0.0, 0.0, 0.0, 1.0],
           "reward": -1.0, "terminated": False, "truncated": False, "last_action": 0, "t": 0.0}
    msg.update(over)
    return msg


def _exp(run: str, **over: object) -> dict:
    msg = {"v": SCHEMA_VERSION, "kind": "experience", "run": run, "actor_id": "rogue",
           "seq": 0, "episode": 0, "step": 0, "s": [0.0, 0.0, 0.0, 1.0], "a": 0, "r": -1.0,
           "s2": [1.0, 0.0, 0.0, 1.0], "terminal": False}
    msg.update(over)
    return msg


def _batch(run: str, **over: object) -> dict:
    """The live experience key carries batches: one experience, from its own actor."""
    exp = _exp(run, **over)
    return {"v": SCHEMA_VERSION, "kind": "experience_batch", "run": run,
            "source": exp["actor_id"], "experiences": [exp]}


def _huge_array() -> bytes:
    header = msgpack.packb(["<f8", [10**9], b""], use_bin_type=True)
    return msgpack.packb({"state": msgpack.ExtType(NDARRAY_EXT, header)}, use_bin_type=True)


def _ticks(run_dir: Path) -> int:
    try:
        return int(json.loads((run_dir / "metrics" / "actor.json").read_text()).get("ticks", 0))
    except (OSError, ValueError):
        return 0


@pytest.mark.slow
def test_garbage_everywhere_and_a_flood(processes: Processes, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    log = tmp_path / "supervisor.log"
    proc = processes.start(
        rtmba_cmd("run", "--env", "taxi", "--agent", "rmax", "--episodes", "5",
                  "--max-steps", "40", "--rate", "20", "--seed", "5", "--run-dir", str(run_dir),
                  "--timeout", "150", "--quiet"),
        log=log,
    )
    # The actor is acting, so it has subscribed: what is sent now reaches it.
    assert wait_for(lambda: _ticks(run_dir) > 0, 60)
    config = tomllib.loads((run_dir / "config.toml").read_text())
    run = config["run"]["name"]
    root = f"rtmba/{run}"
    session = _session(config["bus"]["connect"][0])
    try:
        obs_key = f"{root}/env/env0/observation"
        exp_key = f"{root}/experience/rogue"
        valid = encode(_obs(run))
        bad_observations = [
            b"\x00\xff random bytes \x13",
            valid[: len(valid) // 2],                       # truncated msgpack
            encode([1, 2, 3]),                              # msgpack, wrong kind
            encode({**_obs(run), "kind": "action"}),        # valid map, wrong kind
            encode(_obs(run, v=99)),                        # wrong schema version
            encode(_obs("another-run")),                    # another run's message
            encode(_obs(run, state=[0.0, 0.0, 0.0])),        # wrong state dimension
            encode(_obs(run, state=[float("nan"), 0, 0, 1])),  # NaN
            encode(_obs(run, reward=float("inf"))),         # infinity
            encode(_obs(run, state=[9.0, 0.0, 0.0, 1.0])),   # out of the declared range
            encode(_obs(run, last_action=17)),              # out-of-range action
            _huge_array(),                                  # a size cap
        ]
        bad_experiences = [
            encode(_batch(run, a=9)),
            encode(_batch(run, s=[0.0, 0.0, 0.0], s2=[0.0, 0.0, 0.0])),
            encode(_batch(run, r=float("nan"))),
            encode({**_batch(run), "run": "another-run"}),
            encode({**_batch(run), "source": "someone-else"}),  # not the batch's own actor
            encode(_exp(run)),                               # a lone experience, not a batch
            encode(_batch(run, actor_id="actor0", seq=0)),   # a duplicate of a learned seq
        ]
        for payload in bad_observations:
            session.put(obs_key, payload)
        for payload in bad_experiences:
            session.put(exp_key, payload)
        session.put(f"{root}/env/env0/action", encode(
            {"v": SCHEMA_VERSION, "kind": "action", "run": run, "actor_id": "x", "seq": 0,
             "action": 99}))
        session.put(f"{root}/policy/rogue", encode(
            {"v": SCHEMA_VERSION, "kind": "policy", "run": run, "planner_id": "rogue",
             "version": 1, "states": np.zeros((1, 2)),
             "q": np.zeros((1, 6))}))
        session.put(f"{root}/model/rogue", encode(
            {"v": SCHEMA_VERSION, "kind": "model", "run": run, "learner_id": "rogue",
             "agent": "rmax", "version": 10**6, "experience_seq": -1, "learned": 0,
             "model": {"states": "nonsense"}}))
        # A flood at 10x the 20 Hz control rate on the observation and experience keys,
        # for 5 s, with messages that decode but belong to another run.
        flood_obs = encode(_obs("another-run"))
        flood_exp = encode(_batch("another-run"))
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            session.put(obs_key, flood_obs)
            session.put(exp_key, flood_exp)
            time.sleep(1 / 200)
    finally:
        session.close()
    assert proc.wait(timeout=180) == 0, log.read_text()[-3000:]
    metrics = read_json(run_dir / "metrics.json")
    actor, learner = metrics["actor"]["rejected"], metrics["learner"]["rejected"]
    for reason in ("malformed", "wrong_kind", "wrong_schema_version", "wrong_run",
                   "wrong_dimension", "invalid", "out_of_range_state", "out_of_range_action",
                   "too_large"):
        assert actor.get(reason, 0) >= 1, (reason, actor)
    assert actor["wrong_run"] >= 500  # the flood, counted
    for reason in ("out_of_range_action", "wrong_dimension", "wrong_run", "wrong_kind"):
        assert learner.get(reason, 0) >= 1, (reason, learner)
    assert learner.get("invalid", 0) >= 2, learner  # NaN reward, and the foreign actor
    assert learner.get("duplicate", 0) >= 1
    assert metrics["env"]["rejected"]["out_of_range_action"] >= 1
    assert metrics["planner"]["rejected"]["invalid_model"] >= 1
    # Nothing learned from garbage: exactly the env's transitions, and the actor held 20 Hz.
    steps = sum(int(r["steps"]) for r in read_episodes(run_dir))
    assert metrics["experiences"]["learned"] == steps
    assert metrics["actor"]["deadline_misses"] <= 2, metrics["actor"]
    assert metrics["actor"]["lateness_ms"]["p99"] < 5.0
