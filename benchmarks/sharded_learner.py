"""Update latency of a sharded TEXPLORE learner on Light World, with 1, 2 and 3 shards.

Two measurements per shard count S:

``offline``: in one process, S shard learners (each the learner service's agent with its
part of the outputs) trained on ``--experiences`` random-policy transitions; then per
further single experience, what a shard does before its part reaches zenoh: absorb,
snapshot, ``to_dict``, the ``ModelSnapshot`` msgpack-encoded. The slowest shard's median
(and p90) is an update's latency when the shards run side by side on their own cores.

``system``: ``rtmba run --learner-shards S`` budgeted (``--rollouts``, one experience per
action) as real processes: each shard's ``update_ms`` (absorb) and ``publish_ms`` (absorb
to the part handed to zenoh), and the planner's ``model_ready_ms`` (from the first part
of a consistent set leaving its learner to the combined model in the planner's hands; for
S = 1 from the snapshot leaving the learner), ``parts_wait_ms`` (from that part's arrival
to the last one's) and ``combine_ms``. On a machine with fewer cores than processes the
shards share them, so ratios within one run say more than the absolute times.

Prints one JSON object:

    python benchmarks/sharded_learner.py --shards 1,2,3 --episodes 3 --max-steps 200

``--plot PNG`` draws the medians (``--from-json FILE --plot PNG``: from an earlier output).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import metrics, rtmba_run  # noqa: E402
from services.agents import make_learner  # noqa: E402
from services.env.random_play import random_transitions  # noqa: E402
from services.env.registry import make_env  # noqa: E402
from shared.codec import encode  # noqa: E402
from shared.config import LearnerConfig  # noqa: E402
from shared.messages import ModelSnapshot  # noqa: E402
from shared.transition import Transition  # noqa: E402


def offline(shards: int, data: list[Transition], updates: int) -> dict[str, Any]:
    spec = make_env("lightworld", {}, 0).spec
    times = np.zeros((shards, updates))
    sizes = np.zeros(shards)
    for k in range(shards):
        agent = make_learner(spec, LearnerConfig(agent="texplore", seed=1, shard=k,
                                                 shards=shards))
        part = {} if shards == 1 else {"shard": k, "shards": shards,
                                       "outputs": agent.part_outputs}
        train, more = data[:-updates], data[-updates:]
        for i in range(0, len(train), 50):
            agent.absorb(train[i:i + 50])
        agent.snapshot()  # the flat-tree cache warm, as a running learner has it
        for j, t in enumerate(more):
            started = time.perf_counter()
            agent.absorb([t])
            msg = ModelSnapshot(run="bench", learner_id=f"learner{k}", agent="texplore",
                                version=j + 1, experience_seq=j, learned=len(train) + j + 1,
                                model=agent.snapshot(), t=time.time(), **part)
            sizes[k] = len(encode(msg.model_dump()))
            times[k, j] = (time.perf_counter() - started) * 1e3
    medians = np.median(times, axis=1)
    slowest = int(np.argmax(medians))
    return {"update_ms_p50": round(float(medians[slowest]), 3),
            "update_ms_p90": round(float(np.percentile(times[slowest], 90)), 3),
            "update_ms_p50_by_shard": [round(float(m), 3) for m in medians],
            "part_kb_by_shard": [round(float(b) / 1024, 1) for b in sizes]}


def _hist(h: Any) -> dict[str, float] | None:
    if not isinstance(h, dict):
        return None
    return {k: round(float(h[k]), 3) for k in ("p50", "p99", "max") if k in h} | \
        {"n": int(h.get("n", 0))}


def system(shards: int, args: argparse.Namespace, root: Path) -> dict[str, Any]:
    run_dir = root / f"shards-{shards}"
    started = time.monotonic()
    code = rtmba_run(["--env", "lightworld", "--agent", "texplore", "--learner-shards",
                      str(shards), "--episodes", str(args.episodes), "--max-steps",
                      str(args.max_steps), "--rollouts", str(args.rollouts), "--seed", "1",
                      "--quiet", "--run-dir", str(run_dir)], root / f"shards-{shards}.log",
                     timeout_s=args.timeout)
    out: dict[str, Any] = {"exit_code": code, "wall_s": round(time.monotonic() - started, 1)}
    try:
        m = metrics(run_dir)
    except (OSError, ValueError):
        return out | {"error": f"no metrics.json; see {root / f'shards-{shards}.log'}"}
    learners = m.get("learners") or {"learner": m.get("learner", {})}
    planner = m.get("planner", {})
    out.update({
        "steps": m.get("run", {}).get("steps"),
        "learned_by_shard": {k: v.get("learned") for k, v in learners.items()},
        "update_ms_by_shard": {k: _hist(v.get("update_ms")) for k, v in learners.items()},
        "publish_ms_by_shard": {k: _hist(v.get("publish_ms")) for k, v in learners.items()},
        "planner_model_ready_ms": _hist(planner.get("model_ready_ms")),
        "planner_parts_wait_ms": _hist(planner.get("parts_wait_ms")),
        "planner_combine_ms": _hist(planner.get("combine_ms")),
        "planner_models_loaded": planner.get("models_loaded"),
        "actor_decision_ms": _hist(m.get("actor", {}).get("decision_ms")),
        "peak_rss_mb": m.get("run", {}).get("peak_rss_mb"),
    })
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    """Bars per shard count: the offline update (slowest shard), and in the system run the
    slowest shard's update_ms and publish_ms and the planner's model_ready_ms (medians)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = list(result["offline"])
    series = {"offline update, slowest shard": [result["offline"][s]["update_ms_p50"]
                                                for s in counts]}
    system_runs = result.get("system", {})
    if system_runs:
        def worst(s: str, field: str) -> float:
            hists = system_runs[s].get(field) or {}
            return max((h["p50"] for h in hists.values() if h), default=float("nan"))

        series["system: learner update_ms (absorb), slowest shard"] = [
            worst(s, "update_ms_by_shard") for s in counts]
        series["system: learner publish_ms, slowest shard"] = [
            worst(s, "publish_ms_by_shard") for s in counts]
        series["system: planner model_ready_ms"] = [
            (system_runs[s].get("planner_model_ready_ms") or {}).get("p50", float("nan"))
            for s in counts]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.8 / len(series)
    for k, (label, values) in enumerate(series.items()):
        xs = [i + (k - (len(series) - 1) / 2) * width for i in range(len(counts))]
        ax.bar(xs, values, width, label=label)
    ax.set_xticks(range(len(counts)), [f"{s} shard{'s' if s != '1' else ''}" for s in counts])
    ax.set_ylabel("median ms per update")
    ax.set_title("Sharded TEXPLORE learner, Light World (2 shared cores)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shards", default="1,2,3", help="shard counts, comma-separated")
    p.add_argument("--experiences", type=int, default=1000,
                   help="offline: transitions learned before the timed updates")
    p.add_argument("--updates", type=int, default=100, help="offline: timed single updates")
    p.add_argument("--episodes", type=int, default=3, help="system: episodes per run")
    p.add_argument("--max-steps", type=int, default=200, help="system: steps per episode")
    p.add_argument("--rollouts", type=int, default=10, help="system: rollouts per action")
    p.add_argument("--timeout", type=float, default=1800, help="system: seconds per run")
    p.add_argument("--no-system", action="store_true", help="offline measurement only")
    p.add_argument("--out", help="run directories here (default: a temporary one)")
    p.add_argument("--plot", metavar="PNG", help="also draw the medians as bars here")
    p.add_argument("--from-json", metavar="FILE",
                   help="draw --plot from this script's earlier output; measure nothing")
    args = p.parse_args()
    if args.from_json:
        if not args.plot:
            p.error("--from-json only draws: give --plot PNG")
        plot(json.loads(Path(args.from_json).read_text()), Path(args.plot))
        return
    counts = [int(s) for s in args.shards.split(",")]
    _, data = random_transitions("lightworld", args.experiences + args.updates, seed=0)
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="sharded-learner-"))
    root.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "what": "sharded TEXPLORE learner update latency, Light World (17 features, 18 "
                "forests)",
        "cpus": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2),
        "offline": {str(s): offline(s, data, args.updates) for s in counts},
    }
    if not args.no_system:
        result["system"] = {str(s): system(s, args, root) for s in counts}
    result["load_avg_1m_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))
    if args.plot:
        plot(result, Path(args.plot))


if __name__ == "__main__":
    main()
