"""Two hosts (network namespaces) over a shaped link: the long versions of the scenarios.

Prints one JSON object per scenario, beside the single-host run with the same settings:

- ``single``: plain ``rtmba run`` on one host (budgeted, same seed and episodes);
- ``a``: 20 ms +- 5 ms one-way delay, 10 Mbit/s; ``b``: the same and 1% datagram loss
  each way; each a budgeted learning run (episode rewards, window means, wall time,
  decision latency) and a real-time run at 10 Hz (rate, deadline misses, lateness);
- ``c``: real time at 10 Hz, the link cut for ``--cut`` seconds and restored (rate during
  the cut, time until the learner has every experience, time until a new policy);
- every scenario: bytes on the wire each way (from the proxy), drops, and the size and
  transfer time of the policies crossing the link and of a model snapshot fetched
  across it. ``--compression off`` turns zenoh's link compression off to compare.

    sudo python benchmarks/two_hosts.py --episodes 40 --rate-s 60 --out runs/bench-two-hosts

Needs root (network namespaces); see deploy/netlab.py and docs/deployment.md.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import episodes as read_episodes  # noqa: E402
from benchmarks.common import rtmba_run  # noqa: E402
from deploy.netlab import (  # noqa: E402
    Deployment,
    Lab,
    LabUnavailable,
    ProcGroup,
    read_json,
    service_metrics,
    wait_for,
)

WINDOWS = [(1, 10), (11, 20), (21, 40), (41, 60), (61, 100), (101, 200)]


def windows(rewards: list[float]) -> dict[str, float]:
    out = {}
    for first, last in WINDOWS:
        chunk = rewards[first - 1:last]
        if len(chunk) == last - first + 1:
            out[f"{first}-{last}"] = round(sum(chunk) / len(chunk), 1)
    return out


def done_rows(run_dir: Path) -> list[dict[str, str]]:
    try:
        return [r for r in read_episodes(run_dir) if r.get("total_steps")]
    except OSError:
        return []


def single_host(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    run_dir = out / "single"
    flags = ["--env", "taxi", "--agent", "rmax", "--episodes", str(args.episodes),
             "--rollouts", "1", "--seed", str(args.seed), "--run-dir", str(run_dir), "--quiet"]
    if args.max_steps:
        flags += ["--max-steps", str(args.max_steps)]
    started = time.monotonic()
    code = rtmba_run(flags, out / "single.log")
    if code != 0:
        raise RuntimeError(f"single-host run exited {code}; see {out}/single.log")
    rewards = [float(r["reward"]) for r in done_rows(run_dir)]
    steps = sum(int(r["steps"]) for r in done_rows(run_dir))
    return {"rewards": rewards, "windows": windows(rewards), "steps": steps,
            "wall_s": round(time.monotonic() - started, 1),
            "steps_per_s": round(steps / max(1e-9, time.monotonic() - started), 1)}


def learning(dep: Deployment, out: Path, args: argparse.Namespace, tag: str) -> dict[str, Any]:
    run, run_dir = f"learn-{tag}", out / f"learn-{tag}"
    dep.start_probe(run)
    started = time.monotonic()
    dep.start_services(run, run_dir, budgeted=True, episodes=args.episodes,
                       max_steps=args.max_steps, seed=args.seed,
                       actor_after=lambda: dep.probe().get("policies", 0) >= 1)
    ok = wait_for(lambda: len(done_rows(run_dir / "env")) >= args.episodes, args.timeout, 1.0)
    wall = time.monotonic() - started
    rows = done_rows(run_dir / "env")
    rewards = [float(r["reward"]) for r in rows]
    steps = sum(int(r["steps"]) for r in rows)
    time.sleep(2.0)
    actor, learner = service_metrics(run_dir, "actor"), service_metrics(run_dir, "learner")
    result = {"finished": ok, "rewards": rewards, "windows": windows(rewards), "steps": steps,
              "wall_s": round(wall, 1), "steps_per_s": round(steps / max(wall, 1e-9), 1),
              "decision_ms": actor.get("decision_ms"),
              "budget_timeouts": actor.get("budget_timeouts", 0),
              "fallback_actions": actor.get("fallback_actions", 0),
              "sent": actor.get("experience_log_size"), "learned": learner.get("learned"),
              "model_versions": learner.get("model_versions"), "probe": dep.probe()}
    dep.stop_services()
    return result


def realtime(dep: Deployment, out: Path, args: argparse.Namespace, tag: str,
             cut_s: float | None = None) -> dict[str, Any]:
    run, run_dir = f"rate-{tag}", out / f"rate-{tag}"
    dep.start_probe(run)
    dep.start_services(run, run_dir, budgeted=False, episodes=None, max_steps=None,
                       seed=args.seed, actor_after=lambda: dep.probe().get("policies", 0) >= 1)
    wait_for(lambda: service_metrics(run_dir, "actor").get("ticks", 0) >= 20, 60)
    first = service_metrics(run_dir, "actor")
    result: dict[str, Any] = {}
    if cut_s is None:
        time.sleep(args.rate_s)
    else:
        time.sleep(args.before_cut_s)
        before = service_metrics(run_dir, "actor")
        dep.lab.cut()
        try:
            time.sleep(cut_s)
            during = service_metrics(run_dir, "actor")
        finally:
            dep.lab.restore()
        restored = time.monotonic()
        n = int(during.get("experience_log_size", 0))
        caught = wait_for(lambda: service_metrics(run_dir, "learner").get("learned", 0) >= n, 60,
                          0.2)
        caught_s = time.monotonic() - restored

        def newer() -> bool:
            a = service_metrics(run_dir, "actor")
            return (a.get("last_model_version", -1) > during.get("last_model_version", -1)
                    and a.get("policies_received", 0) > during.get("policies_received", 0))

        fresh = wait_for(newer, 60, 0.2)
        result["cut"] = {
            "cut_s": cut_s,
            "rate_hz_during": round((during["ticks"] - before["ticks"]) / cut_s, 2),
            "misses_during": during.get("deadline_misses", 0) - before.get("deadline_misses", 0),
            "fallbacks_during": during.get("fallback_actions", 0)
            - before.get("fallback_actions", 0),
            "learner_caught_up": caught, "caught_up_s": round(caught_s, 2),
            "new_policy": fresh, "new_policy_s": round(time.monotonic() - restored, 2),
        }
        time.sleep(2.0)
    last = service_metrics(run_dir, "actor")
    learner = service_metrics(run_dir, "learner")
    result.update({
        "rate_hz": round((last["ticks"] - first["ticks"])
                         / max(1e-9, last["_written"] - first["_written"]), 2),
        "ticks": last.get("ticks"), "deadline_misses": last.get("deadline_misses", 0),
        "lateness_ms": last.get("lateness_ms"), "fallback_actions": last.get("fallback_actions", 0),
        "policy_age_ms": last.get("policy_age_ms"),
        "sent": last.get("experience_log_size"), "learned": learner.get("learned"),
        "gap_queries": learner.get("gap_queries", 0),
        "gap_recovered": learner.get("gap_recovered", 0), "probe": dep.probe(),
    })
    dep.stop_services()
    return result


def scenario(lab: Lab, out: Path, args: argparse.Namespace, tag: str,
             **shape: Any) -> dict[str, Any]:
    group = ProcGroup()
    root = out / f"scenario-{tag}"
    try:
        dep = Deployment(lab, group, root, compression=args.compression == "on",
                         seed=args.seed, **shape)
        dep.start_network()
        result: dict[str, Any] = {"shape": dep.shape}
        if tag == "c":
            result["realtime"] = realtime(dep, root, args, tag, cut_s=args.cut)
        else:
            result["learning"] = learning(dep, root, args, tag)
            result["realtime"] = realtime(dep, root, args, tag)
        result["wire"] = read_json(dep.proxy_stats)
        return result
    finally:
        group.reap()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=None, help="per-episode cap")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--rate-s", type=float, default=60.0, help="real-time run length")
    parser.add_argument("--cut", type=float, default=10.0, help="link cut, seconds")
    parser.add_argument("--before-cut-s", type=float, default=20.0)
    parser.add_argument("--compression", choices=["on", "off"], default="on")
    parser.add_argument("--scenarios", default="single,a,b,c")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per learning run")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-two-hosts"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    wanted = args.scenarios.split(",")

    def on_term(*_: Any) -> None:
        raise KeyboardInterrupt  # so the processes are reaped and the namespaces removed

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    lab = Lab()
    try:
        lab.create()
    except LabUnavailable as exc:
        print(f"two_hosts: cannot build the namespaces: {exc}", file=sys.stderr)
        return 2
    shapes = {"a": {"delay_ms": 20, "jitter_ms": 5, "loss": 0.0, "mbit": 10},
              "b": {"delay_ms": 20, "jitter_ms": 5, "loss": 0.01, "mbit": 10},
              "c": {"delay_ms": 20, "jitter_ms": 5, "loss": 0.0, "mbit": 10}}
    try:
        for tag in wanted:
            if tag == "single":
                result = single_host(args, args.out)
            else:
                result = scenario(lab, args.out, args, tag, **shapes[tag])
            print(json.dumps({"scenario": tag, **result}), flush=True)
            (args.out / f"{tag}.json").write_text(json.dumps(result, indent=1))
    finally:
        lab.destroy()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
