"""Memory footprint of a whole TEXPLORE Taxi run: every process's peak resident set.

Two runs of the product's own command, one per step count (default 6,000 and 50,000):

    rtmba run --env taxi --agent texplore --steps N --rate 100 --seed 1 --quiet

Real time at ``--rate`` Hz (the actor acts at that rate on whatever plan the planner has),
so that 50,000 steps take minutes instead of hours: memory, not reward, is measured here.
The learner is TEXPLORE's, its full model, and the planner the env's default for TEXPLORE
(value iteration over Taxi's 500 states). At 100 Hz the learner falls behind the actor
(on this 2-core machine it learns some 10,000 of 50,000 experiences) and catches up by
batches and gap queries: each run reports ``learned``, and ``benchmarks/learner_memory.py``
measures the learner's growth per experience on its own.

A warm-up run goes first (as long as the short one), so that both measured runs find
numba's compiled kernels in its on-disk cache, as every run but the first after a code
change does (compiling them costs the learner and the planner over 100 MB more at their
peak: ``warmup`` shows it when the cache was cold).

The per-process peaks are the supervisor's own (``run.peak_rss_mb_by_service`` in the run's
metrics.json: each child's resident set sampled every second), read generically, so a fleet's
``actor0``, ``actor1``, ... appear under their names. ``total_mb_*`` is the supervisor's
``run.peak_rss_mb``: the peak of the children's summed resident sets at one sample (not the
sum of their separate peaks) and without the supervisor itself, which this script samples
from outside (``supervisor_mb_*``: the ``rtmba run`` process's own peak).
``pss_mb_*_with_supervisor`` is the peak summed proportional set of the whole tree, the
supervisor included: the memory the run takes from the machine, shared libraries once.

Prints one JSON object:

    python benchmarks/footprint.py                      # 6,000 and 50,000 steps
    python benchmarks/footprint.py --steps 2000,10000   # shorter

``--plot PNG`` draws the per-process peaks as bars (``--from-json NOW.json [--before
BEFORE.json] --plot PNG``: from earlier outputs, an earlier state of the code beside).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO, child_env, metrics  # noqa: E402

MB = 2**20


class PeakSampler:
    """Samples on a thread every ``period_s``: the resident set of one process (``peak``)
    and the proportional set of it and all its descendants (``peak_pss``: each shared page
    split among the processes mapping it, so the libraries every child maps, such as
    zenoh's, numpy's and Python's, count once in the sum, as in one process)."""

    def __init__(self, pid: int, period_s: float = 1.0) -> None:
        self.peak = 0
        self.peak_pss = 0
        self._proc = psutil.Process(pid)
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.peak = max(self.peak, self._proc.memory_info().rss)
                tree = [self._proc, *self._proc.children(recursive=True)]
            except psutil.Error:  # the process is gone
                return
            pss = 0
            for proc in tree:
                try:
                    pss += proc.memory_full_info().pss
                except psutil.Error:  # a child that just ended
                    pass
            self.peak_pss = max(self.peak_pss, pss)
            self._stop.wait(self._period_s)

    def stop(self) -> int:
        self._stop.set()
        self._thread.join()
        return self.peak


def run_command(steps: int, args: argparse.Namespace, run_dir: Path) -> list[str]:
    return ["rtmba", "run", "--env", "taxi", "--agent", "texplore", "--steps", str(steps),
            "--rate", str(args.rate), "--seed", str(args.seed), "--quiet",
            "--run-dir", str(run_dir), *args.extra]


def one_run(steps: int, args: argparse.Namespace, root: Path, name: str = "steps"
            ) -> dict[str, Any]:
    run_dir = root / f"{name}-{steps}"
    command = run_command(steps, args, run_dir)
    log = root / f"{name}-{steps}.log"
    started = time.monotonic()
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "rtmba", *command[1:]], stdout=out,
                                stderr=subprocess.STDOUT, env=child_env(), cwd=REPO,
                                start_new_session=True)
        sampler = PeakSampler(proc.pid)
        try:
            code = proc.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            code = proc.wait()
        supervisor_peak = sampler.stop()
    out_: dict[str, Any] = {"command": " ".join(command), "exit_code": code,
                            "wall_s": round(time.monotonic() - started, 1),
                            "supervisor_mb": round(supervisor_peak / MB, 1),
                            "pss_mb_with_supervisor": round(sampler.peak_pss / MB, 1)}
    try:
        run = metrics(run_dir).get("run", {})
    except (OSError, ValueError):
        return out_ | {"error": f"no metrics.json; see {log}"}
    m = metrics(run_dir)
    shards = m.get("learners") or {"learner": m.get("learner", {})}  # a sharded learner's
    learners = {name: part.get("learned") for name, part in shards.items()}
    return out_ | {"steps": run.get("steps"), "learned": learners,
                   "total_mb": run.get("peak_rss_mb"),
                   "by_process_mb": run.get("peak_rss_mb_by_service", {})}


def plot(results: list[tuple[str, dict[str, Any]]], path: Path) -> None:
    """Stacked bars, one per (result, step count): each process's peak resident MB."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({n for _, r in results for n in r["by_process_mb"]})
    bars: list[tuple[str, dict[str, float]]] = []
    for label, r in results:
        counts = sorted({int(k[3:]) for v in r["by_process_mb"].values() for k in v})
        for n in counts:
            bars.append((f"{label}\n{n:,} steps",
                         {p: r["by_process_mb"][p].get(f"at_{n}") or 0.0
                          for p in r["by_process_mb"]}))
    fig, ax = plt.subplots(figsize=(1.6 * len(bars) + 2, 4))
    bottom = [0.0] * len(bars)
    for name in names:
        heights = [b.get(name, 0.0) for _, b in bars]
        ax.bar(range(len(bars)), heights, 0.6, bottom=bottom, label=name)
        bottom = [x + h for x, h in zip(bottom, heights, strict=True)]
    ax.axhline(410, color="k", ls="--", lw=0.8, label="0.41 GB")
    ax.set_xticks(range(len(bars)), [label for label, _ in bars], fontsize=8)
    ax.set_ylabel("peak resident MB (sum of each process's peak)")
    ax.set_title("TEXPLORE on Taxi, rtmba run --rate 100: every process")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", default="6000,50000",
                   help="two step counts, comma-separated: the short and the long run")
    p.add_argument("--rate", type=float, default=100.0, help="actor rate, Hz (real time)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--timeout", type=float, default=1800, help="seconds per run")
    p.add_argument("--warmup-steps", type=int, default=None,
                   help="steps of the unmeasured first run (default: the short run's; 0: "
                   "none). Shorter may not reach every kernel: the learner falls behind "
                   "while it compiles and the planner's are first run once it has a model")
    p.add_argument("--out", help="run directories here (default: a temporary one)")
    p.add_argument("--plot", metavar="PNG", help="also draw the per-process peaks here")
    p.add_argument("--from-json", metavar="FILE",
                   help="draw --plot from this script's earlier output; measure nothing")
    p.add_argument("--before", metavar="FILE",
                   help="with --from-json: an earlier output drawn beside it")
    p.add_argument("extra", nargs="*", help="more `rtmba run` flags, after --")
    args = p.parse_args()
    if args.from_json:
        if not args.plot:
            p.error("--from-json only draws: give --plot PNG")
        drawn = [("before", json.loads(Path(args.before).read_text()))] if args.before else []
        drawn.append(("now", json.loads(Path(args.from_json).read_text())))
        plot(drawn, Path(args.plot))
        return
    counts = [int(s) for s in args.steps.split(",")]
    if len(counts) != 2 or counts[0] >= counts[1] or counts[0] <= 0:
        p.error(f"--steps wants two increasing positive counts like 6000,50000, "
                f"not {args.steps!r}")
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="footprint-"))
    root.mkdir(parents=True, exist_ok=True)
    short, long_ = counts
    result: dict[str, Any] = {
        "what": "peak resident MB of every process of a TEXPLORE Taxi run (rtmba run)",
        "cpus": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2),
        "totals_include_supervisor": False,
    }
    warmup = short if args.warmup_steps is None else args.warmup_steps
    if warmup > 0:
        result["warmup"] = one_run(warmup, args, root, "warmup")
    runs = {n: one_run(n, args, root) for n in counts}
    names = sorted(set(runs[short].get("by_process_mb", {})) |
                   set(runs[long_].get("by_process_mb", {})))
    result["by_process_mb"] = {
        name: {f"at_{n}": runs[n].get("by_process_mb", {}).get(name) for n in counts}
        for name in names}
    for n in counts:
        result[f"total_mb_{n}"] = runs[n].get("total_mb")
        result[f"supervisor_mb_{n}"] = runs[n]["supervisor_mb"]
        result[f"pss_mb_{n}_with_supervisor"] = runs[n]["pss_mb_with_supervisor"]
    if runs[short].get("total_mb") and runs[long_].get("total_mb"):
        result["growth_pct"] = round(
            100 * (runs[long_]["total_mb"] / runs[short]["total_mb"] - 1), 1)
    result["runs"] = {str(n): runs[n] for n in counts}
    result["load_avg_1m_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))
    if args.plot:
        plot([("now", result)], Path(args.plot))


if __name__ == "__main__":
    main()
