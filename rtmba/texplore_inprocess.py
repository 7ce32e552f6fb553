"""TEXPLORE in one process, no bus: env + TexploreModel + UCTPlanner, budgeted planning.

One control step: plan K rollouts from the real state, act (greedy or epsilon-greedy on Q),
observe, update the model with the new transition, hand the planner the new snapshot.
Episodes are capped at ``max_steps_per_episode`` (a capped episode is not terminal).

    python -m rtmba.texplore_inprocess --steps 6000 --seeds 1 2 3 --novelty 3
"""

from __future__ import annotations

import argparse
import csv
import json
import resource
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from services.env.base import Environment
from services.env.registry import make_env
from services.learner.texplore import TexploreModel
from services.planner.uct import Exploration, UCTPlanner, choose_action
from shared.transition import Transition


@dataclass
class RunConfig:
    steps: int = 6000
    rollouts: int = 300  # K rollouts per action
    max_steps_per_episode: int = 1000
    gamma: float = 0.99
    lam: float = 0.1
    max_depth: int = 200
    n_trees: int = 5
    relative: bool = True
    epsilon: float = 0.0
    variance: float = 0.0  # VANIR v
    novelty: float = 0.0  # VANIR n
    ee_visits: int = 0  # explicit exploration: pairs tried fewer times are optimistic
    ee_reward: float | None = None  # their planning reward floor (None: reward max)
    ee_uncertain: float = 0.0  # only when the trees' disagreement is at least this
    ee_terminal: bool = False  # R-Max style: such a pair ends the rollout
    ee_noop: float = 0.0  # only pairs predicted to leave the state unchanged this likely
    ee_known: bool = False  # only in states visited for real (not ones the forest invents)
    vanir_known: bool = False  # VANIR's bonuses too
    history: int = 0  # last k actions in the model's input and the planner's state
    nstates: int | list[int] | None = None  # planner bins (None: 10, car bins on carvel)
    m5: str = "auto"  # M5 for continuous features ("auto"), "none" or "all"
    continuous_reward: bool | None = None  # M5 for the reward (None: the env's description)
    smooth_k: float = 0.0
    leaf_shrink: float = 0.0  # C4.5 leaves shrunk towards their parents (0: raw counts)
    max_states: int | None = None  # the planner's table bound (None: its memory budget)
    exact_k: float | None = None  # experienced reward/termination over the forest's (None: off)
    exact_stays: bool = False  # the root's certain no-ops valued exactly, not by rollouts
    coupled: bool = False  # a rollout step's features sampled with one shared draw
    vanir_scale: str = "mean"  # VANIR's measures averaged over features ("mean") or summed
    planner: str = "uct"  # or "value_iteration": the forest's expected model solved exactly
    joint: bool = False  # the state's change learned as one outcome, not per feature
    ee_unsure: bool = False  # VI's EE: also untried pairs whose reward the trees split on

    def __post_init__(self) -> None:
        if self.ee_unsure and self.planner != "value_iteration":
            raise ValueError("--ee-unsure is value iteration's: add --planner value_iteration")


@dataclass
class RunResult:
    seed: int
    rewards: list[float] = field(default_factory=list)
    states: list[list[float]] = field(default_factory=list)  # each step's state, before acting
    actions: list[int] = field(default_factory=list)  # each step's action
    returns: list[float] = field(default_factory=list)
    starts: list[list[float]] = field(default_factory=list)  # each episode's first state
    lengths: list[int] = field(default_factory=list)  # each finished episode's steps
    terminals: list[bool] = field(default_factory=list)  # each finished episode ended the task
    ends_s: list[float] = field(default_factory=list)  # each finished episode's end, since start
    seconds: float = 0.0
    plan_seconds: float = 0.0
    learn_seconds: float = 0.0
    planner_states: int = 0  # the planner's table at the end
    evicted_states: int = 0  # states the bounded table dropped

    @property
    def cumulative(self) -> float:
        return float(np.sum(self.rewards))


def run(env: Environment, cfg: RunConfig, seed: int) -> RunResult:
    spec = env.spec
    from services.planner.uct_core import DEFAULT_NSTATES

    model = TexploreModel(spec, n_trees=cfg.n_trees, relative=cfg.relative, seed=seed,
                          history=cfg.history, m5=cfg.m5,
                          continuous_reward=spec.reward_continuous
                          if cfg.continuous_reward is None else cfg.continuous_reward,
                          smooth_k=cfg.smooth_k, leaf_shrink=cfg.leaf_shrink,
                          joint=cfg.joint)
    nstates = cfg.nstates if cfg.nstates is not None else DEFAULT_NSTATES.get(spec.name, 10)
    planner = UCTPlanner(spec, gamma=cfg.gamma, lam=cfg.lam, max_depth=cfg.max_depth, seed=seed,
                         exploration=Exploration(cfg.epsilon, cfg.variance, cfg.novelty,
                                                 cfg.ee_visits, cfg.ee_reward, cfg.ee_uncertain,
                                                 cfg.ee_terminal, cfg.ee_noop,
                                                 cfg.ee_known, cfg.vanir_known,
                                                 cfg.vanir_scale),
                         history=cfg.history, nstates=nstates, max_states=cfg.max_states,
                         exact_k=cfg.exact_k, exact_stays=cfg.exact_stays,
                         coupled=cfg.coupled)
    solver = None
    if cfg.planner == "value_iteration":
        from services.planner.cores import ValueIterationCore
        from shared.config import PlannerConfig

        options: dict = {"exploration": "ee" if cfg.ee_visits else "greedy",
                         "ee_visits": cfg.ee_visits, "ee_noop": cfg.ee_noop}
        if cfg.ee_reward is not None:
            options["ee_reward"] = cfg.ee_reward
        if cfg.exact_k is not None:
            options["exact_k"] = cfg.exact_k
        if cfg.ee_unsure:
            options["ee_unsure"] = True
        solver = ValueIterationCore(spec, PlannerConfig(algorithm="value_iteration",
                                                        gamma=cfg.gamma, options=options),
                                    budgeted=True)
    elif cfg.planner != "uct":
        raise ValueError(f"planner must be uct or value_iteration, got {cfg.planner!r}")
    recent: list[int] = []  # the last k actions, most recent first
    rng = np.random.default_rng(seed + 7919)
    for t in env.hints():
        model.add(t._replace(truncated=True))  # a hint stands alone: no history around it
    planner.set_model(model.snapshot(), model.version)
    if solver is not None:
        solver.load_model(model.snapshot().to_dict())
    out = RunResult(seed)
    t_start = time.perf_counter()
    s, _ = env.reset(seed=seed)
    out.starts.append(s.tolist())
    ep_return, ep_steps = 0.0, 0
    for _ in range(cfg.steps):
        t0 = time.perf_counter()
        if solver is not None:
            solver.step(s, True, True, 1.0)
            a = choose_action(solver.q_values(s), rng, cfg.epsilon)
        else:
            planner.plan(s, max_rollouts=cfg.rollouts, history=recent)
            a = choose_action(planner.q_values(s, recent), rng, cfg.epsilon)
        out.plan_seconds += time.perf_counter() - t0
        s2, r, terminated, _, _ = env.step(a)
        t0 = time.perf_counter()
        cut = not terminated and ep_steps + 1 >= cfg.max_steps_per_episode
        model.add_batch([Transition(s, a, float(r), s2, bool(terminated), cut)])
        if cfg.history:
            recent = [a, *recent][: cfg.history]
        if solver is not None:
            solver.load_model(model.snapshot().to_dict())
        else:
            planner.set_model(model.snapshot(), model.version)
        out.learn_seconds += time.perf_counter() - t0
        out.rewards.append(float(r))
        out.states.append(s.tolist())
        out.actions.append(int(a))
        ep_return += r
        ep_steps += 1
        s = s2
        if terminated or ep_steps >= cfg.max_steps_per_episode:
            out.returns.append(ep_return)
            out.lengths.append(ep_steps)
            out.terminals.append(bool(terminated))
            out.ends_s.append(time.perf_counter() - t_start)
            ep_return, ep_steps = 0.0, 0
            recent = []
            s, _ = env.reset()
            out.starts.append(s.tolist())
    out.seconds = time.perf_counter() - t_start
    out.planner_states, out.evicted_states = planner.num_states, planner.evicted_states
    return out


def write_run_dir(path: Path, env_name: str, env_opts: dict[str, str], res: RunResult,
                  cfg: RunConfig) -> None:
    """``path/episodes.csv`` and ``config.toml`` as ``rtmba run`` writes them, so ``rtmba
    plot`` and ``rtmba summary`` read an in-process run like a bus run; and ``result.json``
    (the settings, and every step's state, action and reward)."""
    path.mkdir(parents=True, exist_ok=True)
    with (path / "episodes.csv").open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["episode", "reward", "steps", "wall_s", "terminal", "total_steps"])
        total, last_end = 0, 0.0
        for i, (ret, n, term, end) in enumerate(zip(res.returns, res.lengths, res.terminals,
                                                    res.ends_s, strict=True)):
            total += n
            # wall_s is the episode's own duration, as in a bus run's episodes.csv.
            out.writerow([i + 1, ret, n, round(end - last_end, 3), int(term), total])
            last_end = end
    opts = "".join(f"{k} = {json.dumps(v)}\n" for k, v in env_opts.items())
    # History, exploration and joint effects go where a bus run keeps them, so the run is
    # named by its settings.
    learner = ([f"history = {cfg.history}"] if cfg.history else []) + (
        ["joint = true"] if cfg.joint else [])
    kind = ("vanir" if cfg.variance or cfg.novelty else "ee" if cfg.ee_visits else
            "epsilon" if cfg.epsilon else "")
    planner = ([f"history = {cfg.history}"] if cfg.history else []) + (
        [f'exploration = "{kind}"'] if kind else []) + (
        [f"variance = {cfg.variance}", f"novelty = {cfg.novelty}"] if kind == "vanir" else [])
    tables = "".join(f"\n[{name}]\n" + "".join(f"{line}\n" for line in lines)
                     for name, lines in (("learner.options", learner),
                                         ("planner.options", planner)) if lines)
    (path / "config.toml").write_text(
        f'[run]\nagent = "texplore"\nseed = {res.seed}\n\n[env]\nname = "{env_name}"\n'
        + (f"\n[env.options]\n{opts}" if opts else "") + tables
        + (f'\n[planner]\nalgorithm = "{cfg.planner}"\n' if cfg.planner != "uct" else "")
        + f"\n[actor]\nrollouts = {cfg.rollouts}\n")
    (path / "result.json").write_text(json.dumps(
        {"config": asdict(cfg), "seed": res.seed, "cumulative": res.cumulative,
         "returns": res.returns, "rewards": res.rewards, "states": res.states,
         "actions": res.actions}))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="taxi", help="built-in env name")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="one run per seed")
    p.add_argument("--steps", type=int, default=RunConfig.steps, help="steps per run")
    p.add_argument("--rollouts", type=int, default=RunConfig.rollouts,
                   help="K, UCT rollouts per action")
    p.add_argument("--max-depth", type=int, default=RunConfig.max_depth,
                   help="rollout depth limit")
    p.add_argument("--absolute", action="store_true",
                   help="model absolute next values instead of relative changes")
    p.add_argument("--epsilon", type=float, default=0.0, help="epsilon-greedy real actions")
    p.add_argument("--variance", type=float, default=0.0, help="VANIR v (tree disagreement)")
    p.add_argument("--novelty", type=float, default=0.0, help="VANIR n (novelty distance)")
    p.add_argument("--ee-visits", type=int, default=0,
                   help="explicit exploration: (s, a) tried fewer times plan optimistically")
    p.add_argument("--ee-reward", type=float, default=None,
                   help="their reward floor in planning (default: the env's reward max)")
    p.add_argument("--ee-uncertain", type=float, default=0.0,
                   help="only pairs whose trees disagree at least this much")
    p.add_argument("--ee-terminal", action="store_true",
                   help="R-Max style: an unknown pair ends the rollout")
    p.add_argument("--ee-noop", type=float, default=0.0,
                   help="only pairs the model predicts leave the state unchanged this likely")
    p.add_argument("--coupled", action="store_true",
                   help="sample a rollout step's features with one shared draw, likeliest "
                        "outcomes together (marginals unchanged)")
    p.add_argument("--exact-stays", action="store_true",
                   help="value the actions the model is sure change nothing exactly: "
                        "reward + gamma V(s), not by their rollouts")
    p.add_argument("--vanir-known", action="store_true",
                   help="VANIR's bonuses only in states visited for real")
    p.add_argument("--ee-known", action="store_true",
                   help="only in states visited for real, not in ones the forest invents")
    p.add_argument("--gamma", type=float, default=RunConfig.gamma, help="planner discount")
    p.add_argument("--lam", type=float, default=RunConfig.lam, help="UCT lambda")
    p.add_argument("--env-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="env option, e.g. delay=2 (repeatable)")
    p.add_argument("--max-steps", type=int, default=RunConfig.max_steps_per_episode,
                   help="episode step cap (the reference: 1000, 100 for the car)")
    p.add_argument("--history", type=int, default=0, help="k, last actions in model and state")
    p.add_argument("--nstates", type=int, nargs="+", default=None,
                   help="planner bins: one number or one per feature")
    p.add_argument("--m5", default="auto", choices=("auto", "none", "all"),
                   help="M5 regression trees for continuous features")
    p.add_argument("--continuous-reward", action=argparse.BooleanOptionalAction, default=None,
                   help="M5 for the reward (default: when the env's description says the "
                        "reward is real-valued, as carvel's does)")
    p.add_argument("--max-states", type=int, default=None,
                   help="bound of the planner's state table (default: what fits in 128 MB)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write DIR/seed<S>/ (episodes.csv, config.toml, result.json) per seed, "
                        "readable by rtmba plot and rtmba summary")
    p.add_argument("--exact-k", type=float, default=None,
                   help="plan with experienced rewards and terminations, weight n / (n + k)")
    p.add_argument("--vanir-scale", default="mean", choices=("mean", "sum"),
                   help="VANIR's disagreement and novelty averaged over the features (the "
                        "reference's scale) or summed")
    p.add_argument("--planner", default="uct", choices=("uct", "value_iteration"),
                   help="UCT rollouts, or value iteration on the forest's expected model "
                        "over the discrete states it reaches (K and the VANIR flags are UCT's; "
                        "--epsilon, the ee flags and --exact-k apply to both)")
    p.add_argument("--leaf-shrink", type=float, default=0.0,
                   help="C4.5 leaves' distributions shrunk towards their parents' with this "
                        "weight (0: the reference's raw leaf counts)")
    p.add_argument("--joint", action="store_true",
                   help="learn the state's change as one outcome (one forest over the change "
                        "vectors seen), not per feature; discrete features only")
    p.add_argument("--ee-unsure", action="store_true",
                   help="value iteration's explicit exploration: also untried pairs whose "
                        "expected reward lies inside the range the action's rewards took")
    args = p.parse_args(argv)
    env_opts = dict(kv.split("=", 1) for kv in args.env_opt)
    nstates = None if args.nstates is None else (
        args.nstates[0] if len(args.nstates) == 1 else list(args.nstates))
    try:
        cfg = RunConfig(steps=args.steps, rollouts=args.rollouts, max_depth=args.max_depth,
                        relative=not args.absolute, epsilon=args.epsilon, variance=args.variance,
                        novelty=args.novelty, ee_visits=args.ee_visits, ee_reward=args.ee_reward,
                        ee_uncertain=args.ee_uncertain, ee_terminal=args.ee_terminal,
                        ee_noop=args.ee_noop, ee_known=args.ee_known,
                        vanir_known=args.vanir_known,
                        gamma=args.gamma, lam=args.lam, max_steps_per_episode=args.max_steps,
                        history=args.history, nstates=nstates, m5=args.m5,
                        continuous_reward=args.continuous_reward, max_states=args.max_states,
                        exact_k=args.exact_k, exact_stays=args.exact_stays, coupled=args.coupled,
                        vanir_scale=args.vanir_scale, planner=args.planner,
                        leaf_shrink=args.leaf_shrink, joint=args.joint,
                        ee_unsure=args.ee_unsure)
    except ValueError as exc:
        p.error(str(exc))
    results = []
    for seed in args.seeds:
        res = run(make_env(args.env, env_opts or None, seed), cfg, seed)
        if args.out is not None:
            write_run_dir(args.out / f"seed{seed}", args.env, env_opts, res, cfg)
        results.append({
            "seed": seed, "cumulative": res.cumulative, "episodes": len(res.returns),
            "returns": res.returns, "seconds": round(res.seconds, 1),
            "plan_seconds": round(res.plan_seconds, 1),
            "learn_seconds": round(res.learn_seconds, 1),
            "first_half": float(np.sum(res.rewards[: cfg.steps // 2])),
            "reward_counts": {str(v): int(c) for v, c in
                              zip(*np.unique(res.rewards, return_counts=True), strict=True)}
            if len(np.unique(res.rewards)) <= 20 else {},
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "planner_states": res.planner_states, "evicted_states": res.evicted_states,
        })
        print(json.dumps(results[-1]), flush=True)
    print(json.dumps({"config": asdict(cfg), "cumulative": [r["cumulative"] for r in results]}))


if __name__ == "__main__":
    main()
