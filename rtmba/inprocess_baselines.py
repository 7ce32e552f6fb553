"""Q-learning, SARSA(lambda) and Dyna in one process, no bus: quick learning curves on any
registered env, to compare with the reference's figures before running the services.

One step: the agent picks an action (its own exploration), the env steps, the agent
absorbs the transition. Episodes are capped at ``max_steps`` (a capped episode is not
terminal; SARSA is told the episode ended so it bootstraps instead of pairing across it).

    python -m rtmba.inprocess_baselines --agent qlearning --env taxi --seeds 1 2 3 \
        --episodes 300 [--out DIR]

Prints, per seed and across seeds, the mean return in the reference's episode windows and
the cumulative reward over the env's time-constrained lifetime; on Taxi also the reference
figures, and whether each lies inside our 95% prediction interval for one more seed (the
reference is a single seed). ``--out`` also writes results.csv, summary.md and the curve
PNG, as the experiment harness does.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rtmba.plots import run_variant
from rtmba.summary import LIFETIMES, Run, lifetime_reward, t_critical
from services.env.base import Environment
from services.env.registry import make_env
from shared.description import EnvSpec
from shared.transition import Transition

AGENTS = ("qlearning", "sarsa", "dyna")

# Reference C++ window means on stochastic Taxi (benchmarks/reference/windows.csv), seed 1.
REFERENCE_TAXI = {
    "qlearning": {"1-20": -707, "21-40": -413, "41-60": -382, "61-100": -247,
                  "101-200": -123, "201-300": -65},
    "rmax": {"1-20": -1411, "21-40": -517, "41-60": -310, "61-100": -69,
             "101-200": 4.4, "201-300": 5.1},
}
WINDOWS = ((1, 20), (21, 40), (41, 60), (61, 100), (101, 200), (201, 300))


def make_baseline(name: str, spec: EnvSpec, seed: int | None = 0, **options: Any) -> Any:
    """A model-free or Dyna agent by name; ``options`` go to its constructor."""
    if name == "qlearning":
        from services.learner.qlearning import QLearningAgent

        return QLearningAgent(spec, seed=seed, **options)
    if name == "sarsa":
        from services.learner.sarsa import SarsaLambdaAgent

        return SarsaLambdaAgent(spec, seed=seed, **options)
    if name == "dyna":
        from services.learner.dyna import DynaAgent

        return DynaAgent(spec, seed=seed, **options)
    raise ValueError(f"unknown baseline agent {name!r}; expected one of {', '.join(AGENTS)}")


def run_episodes(env: Environment, agent: Any, episodes: int, max_steps: int = 1000,
                 seed: int | None = None) -> list[tuple[float, int]]:
    """(undiscounted return, steps) of each of ``episodes`` episodes."""
    for t in env.hints():
        agent.absorb([t])
    out: list[tuple[float, int]] = []
    for episode in range(episodes):
        s, _ = env.reset(seed=seed if episode == 0 else None)
        total, steps = 0.0, 0
        ended = False
        while steps < max_steps:
            a = agent.act(s)
            s2, r, terminated, truncated, _ = env.step(a)
            total += float(r)
            steps += 1
            agent.absorb([Transition(s, a, float(r), s2, bool(terminated))])
            s = s2
            if terminated:
                ended = True
                break
            if truncated:
                break
        if not ended and hasattr(agent, "end_episode"):
            agent.end_episode()  # a cap or env truncation: not terminal
        out.append((total, steps))
    return out


def window_means(returns: Sequence[float]) -> dict[str, float]:
    out = {}
    for first, last in WINDOWS:
        if len(returns) >= last:
            out[f"{first}-{last}"] = round(float(np.mean(returns[first - 1:last])), 1)
    return out


def prediction_interval(values: Sequence[float]) -> tuple[float, float] | None:
    """95% interval for one more seed's value: mean +- t sd sqrt(1 + 1/n)."""
    n = len(values)
    if n < 2:
        return None
    mean, sd = float(np.mean(values)), float(np.std(values, ddof=1))
    half = t_critical(n - 1) * sd * math.sqrt(1 + 1 / n)
    return mean - half, mean + half


def _parse_options(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--opt {item!r} is not key=value")
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value  # a bare word, e.g. exploration=boltzmann
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", choices=AGENTS, default="qlearning")
    p.add_argument("--env", default="taxi")
    p.add_argument("--env-opt", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE",
                   help="agent constructor option, value as JSON (e.g. k=200, tilings=10)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--out", metavar="DIR", help="also write results.csv, summary.md, PNG")
    args = p.parse_args(argv)
    env_opts = dict(o.split("=", 1) for o in args.env_opt)
    agent_opts = _parse_options(args.opt)
    per_seed: dict[str, Any] = {}
    runs: list[Run] = []
    life = LIFETIMES.get(args.env)
    for seed in args.seeds:
        env = make_env(args.env, env_opts, seed)
        agent = make_baseline(args.agent, env.spec, seed=seed, **agent_opts)
        t0 = time.perf_counter()
        results = run_episodes(env, agent, args.episodes, args.max_steps, seed)
        returns = [r for r, _ in results]
        steps = [n for _, n in results]
        runs.append(Run(args.agent, args.env, seed, returns, steps, [0.0] * len(steps),
                        run_variant(args.env, {"env": {"options": env_opts}})))
        per_seed[str(seed)] = {"windows": window_means(returns), "steps": int(sum(steps)),
                               "seconds": round(time.perf_counter() - t0, 1)}
        if life is not None:
            per_seed[str(seed)]["lifetime"] = round(lifetime_reward(returns, steps, life), 1)
    keys = list(next(iter(per_seed.values()))["windows"])
    mean = {k: round(float(np.mean([v["windows"][k] for v in per_seed.values()])), 1)
            for k in keys}
    result: dict[str, Any] = {"agent": args.agent, "env": args.env, "options": agent_opts,
                              "seeds": per_seed, "mean": mean}
    if life is not None:
        result["lifetime_steps"] = life
        result["lifetime_mean"] = round(float(np.mean([v["lifetime"]
                                                       for v in per_seed.values()])), 1)
    if args.env == "taxi" and not env_opts and args.max_steps == 1000:
        ref = REFERENCE_TAXI.get(args.agent)
        if ref is not None:
            result["reference"] = {k: v for k, v in ref.items() if k in mean}
            inside = {}
            for k, v in result["reference"].items():
                pi = prediction_interval([s["windows"][k] for s in per_seed.values()])
                if pi is not None:
                    inside[k] = {"interval": [round(pi[0], 1), round(pi[1], 1)],
                                 "reference_inside": bool(pi[0] <= v <= pi[1])}
            result["reference_vs_prediction_interval"] = inside
    if args.out:
        from pathlib import Path

        from rtmba.plots import load_reference, plot_all, reference_table
        from rtmba.summary import write_results, write_summary

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "results.csv", runs)
        ref_data = load_reference() if args.max_steps == 1000 else None
        write_summary(out / "summary.md", runs,
                      reference=reference_table(ref_data) if ref_data else None,
                      preamble=[f"In-process {args.agent} (no bus), options {agent_opts}.", ""])
        plot_all(runs, out, ref_data)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
