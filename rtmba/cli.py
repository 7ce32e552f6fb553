"""The ``rtmba`` command: a whole run, or any one service on its own."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rtmba.arg_types import positive_float, positive_int, shard_of
from rtmba.env_flags import user_env_options
from shared.config import Config, ConfigError, load


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{text!r} is not key=value (e.g. deterministic=true)")
    return key.strip(), value.strip()


def _user_env_args(p: argparse.ArgumentParser) -> None:
    """Seeds and gymnasium-adapter flags (each becomes an env option; see docs/own-env.md)."""
    p.add_argument("--seeds", metavar="FILE",
                   help="JSON lines of seed transitions {s, a, r, s2, terminal} the learner "
                        "trains on before the first action")
    p.add_argument("--range", action="append", type=_key_value, default=[],
                   metavar="FEATURE=LO,HI",
                   help="gymnasium Box dimension (name or index) range, needed where its "
                        "bounds are infinite (repeatable)")
    p.add_argument("--bins", type=positive_int, metavar="N",
                   help="continuous features (a built-in env's, or gymnasium Box dimensions) "
                        "as N equal-width integer bins")
    p.add_argument("--decode", metavar="FUNC",
                   help="decoder of a gymnasium Discrete observation into variables: taxi, "
                        "or package.module:function")


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML configuration file (see deploy/single-host.toml)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="router endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--run", dest="run_name", metavar="NAME",
                   help="run name: the key prefix rtmba/<NAME>/ shared by one run's services")
    p.add_argument("--run-dir", metavar="DIR",
                   help="directory for logs, metrics, checkpoints (optional for services)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rtmba",
        description="Real-time model-based reinforcement learning over zenoh.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub.add_parser("experiment", add_help=False,
                   help="run an agents x envs x seeds matrix (rtmba experiment --help)")
    sub.add_parser("reproduce", add_help=False,
                   help="run a published figure's experiment and check its claims "
                        "(rtmba reproduce --list)")
    sub.add_parser("plot", add_help=False,
                   help="learning curves from run directories (rtmba plot --help)")
    sub.add_parser("summary", add_help=False,
                   help="tables of cumulative reward from run directories, beside the "
                        "reference (rtmba summary --help)")
    sub.add_parser("heatmap", add_help=False,
                   help="a PNG of where the agent went in a run (rtmba heatmap --help)")
    sub.add_parser("agents", add_help=False,
                   help="the agents, their parts and every option (rtmba agents --help)")
    run = sub.add_parser("run", help="start a router and all four services (or, with --local, "
                                     "the same agent in one process); run N episodes")
    run.add_argument("--config", help="TOML configuration file; flags override it")
    run.add_argument("--env", help="environment: a built-in name (taxi), "
                                   "package.module:factory, or gym:ID")
    run.add_argument("--env-opt", action="append", type=_key_value, default=[],
                     metavar="KEY=VALUE", help="environment option, e.g. deterministic=true")
    run.add_argument("--agent", metavar="NAME",
                     help="agent (default rmax): rmax, texplore, qlearning, sarsa, dyna, ... "
                          "(rtmba agents lists them)")
    run.add_argument("--local", action="store_true",
                     help="run the agent in this one process: no router, no services; the "
                          "same run directory (budgeted runs give the bus's episodes)")
    run.add_argument("--planner", metavar="NAME",
                     help="planner instead of the agent's own, where its model suits it "
                          "(texplore: value_iteration over a small discrete state space)")
    run.add_argument("--learner-opt", action="append", type=_key_value, default=[],
                     metavar="KEY=VALUE", help="learner option, e.g. n_trees=10 (repeatable; "
                                               "rtmba agents lists them)")
    run.add_argument("--planner-opt", action="append", type=_key_value, default=[],
                     metavar="KEY=VALUE", help="planner option, e.g. exploration=ee "
                                               "(repeatable; rtmba agents lists them)")
    run.add_argument("--set", action="append", type=_key_value, default=[],
                     metavar="SECTION.KEY=VALUE",
                     help="any config key, e.g. planner.gamma=0.95 or actor.epsilon=0.05 "
                          "(repeatable; docs/configuration.md)")
    run.add_argument("--exploration", choices=["greedy", "epsilon", "boltzmann"],
                     help="how the actor picks actions (default: the agent's own)")
    run.add_argument("--episodes", type=positive_int, help="stop after this many episodes")
    run.add_argument("--steps", type=positive_int, metavar="N",
                     help="stop after N steps in all (a continuing task's lifetime)")
    run.add_argument("--seed", type=int, help="random seed for every service")
    run.add_argument("--actors", type=positive_int, metavar="N",
                     help="a fleet: N env+actor pairs feeding one learner (default 1); "
                          "--episodes and --steps count the whole fleet's")
    run.add_argument("--planners", type=positive_int, metavar="P",
                     help="P planners searching from the same states with their own seeds; "
                          "the actors merge their values (default 1)")
    run.add_argument("--learner-shards", type=positive_int, metavar="S",
                     help="S learner processes, each training some of the model's outputs "
                          "on every experience; the planners combine their parts (default 1)")
    timing = run.add_mutually_exclusive_group()
    timing.add_argument("--rate", type=positive_float, metavar="HZ",
                        help="real-time mode: actor control rate (default 10 Hz)")
    timing.add_argument("--rollouts", type=positive_int, metavar="K",
                        help="budgeted mode: act after K planning updates from the current state")
    run.add_argument("--max-steps", type=positive_int, help="per-episode step cap (1000)")
    run.add_argument("--env-mode", choices=["lockstep", "free"],
                     help="lockstep (default) or free-running env")
    run.add_argument("--env-rate", type=positive_float, metavar="HZ",
                     help="free-running env step rate")
    run.add_argument("--run-dir", metavar="DIR",
                     help="results directory (default runs/<timestamp>-<env>-<agent>)")
    run.add_argument("--name", metavar="RUN", help="run name on the bus (default from the dir)")
    run.add_argument("--port", type=int, help="router TCP port on 127.0.0.1 (default: a free one)")
    run.add_argument("--timeout", type=positive_float, metavar="S",
                     help="give up (exit 1) if the episodes are not done after S seconds")
    run.add_argument("--quiet", action="store_true", help="no per-episode progress lines")
    run.add_argument("--resume", metavar="DIR",
                     help="continue the run in DIR from its checkpoints (its config.toml "
                          "decides everything; --episodes may raise the target)")
    _user_env_args(run)

    router = sub.add_parser("router", help="a zenoh router")
    router.add_argument("--config")
    router.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    router.add_argument("--run-dir", help=argparse.SUPPRESS)

    env = sub.add_parser(
        "env", help="serve an environment on the bus",
        usage="rtmba env [serve package.module:factory | gym ID | --name NAME] [options]")
    env.add_argument("form", nargs="?", choices=["serve", "gym"],
                     help="serve TARGET: a user env (package.module:factory); "
                          "gym ID: a gymnasium env")
    env.add_argument("target", nargs="?", help=argparse.SUPPRESS)
    _bus_args(env)
    _user_env_args(env)
    env.add_argument("--id", help="env id (default env0)")
    env.add_argument("--name", dest="env_name", help="environment name (taxi)")
    env.add_argument("--env-opt", action="append", type=_key_value, default=[],
                     metavar="KEY=VALUE")
    env.add_argument("--mode", choices=["lockstep", "free"])
    env.add_argument("--rate", type=positive_float, metavar="HZ", help="free-running rate")
    env.add_argument("--max-steps", type=positive_int)
    env.add_argument("--episodes", type=positive_int)
    env.add_argument("--seed", type=int)
    env.add_argument("--episodes-file", metavar="NAME",
                     help="its per-episode CSV in the run dir (default episodes.csv)")

    actor = sub.add_parser("actor", help="the control loop")
    _bus_args(actor)
    actor.add_argument("--id")
    actor.add_argument("--env-id")
    timing = actor.add_mutually_exclusive_group()
    timing.add_argument("--rate", type=positive_float, metavar="HZ")
    timing.add_argument("--rollouts", type=positive_int, metavar="K")
    actor.add_argument("--seed", type=int)

    learner = sub.add_parser("learner", help="model learning")
    _bus_args(learner)
    learner.add_argument("--id")
    learner.add_argument("--env-id")
    learner.add_argument("--agent", metavar="NAME", help="the agent whose learner runs")
    learner.add_argument("--seed", type=int)
    learner.add_argument("--shard", type=shard_of, metavar="I/S",
                         help="train shard I (from 0) of S of the model's outputs")

    planner = sub.add_parser("planner", help="planning")
    _bus_args(planner)
    planner.add_argument("--id")
    planner.add_argument("--env-id")
    planner.add_argument("--algorithm", metavar="NAME",
                         help="value_iteration or uct (rtmba agents lists the planners)")
    planner.add_argument("--seed", type=int)
    return parser


def _common_overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if getattr(args, "connect", None):
        out["bus.connect"] = args.connect
    if getattr(args, "run_name", None):
        out["run.name"] = args.run_name
    if getattr(args, "run_dir", None):
        out["run.dir"] = args.run_dir
    return out


def service_config(args: argparse.Namespace) -> Config:
    o = _common_overrides(args)
    cmd = args.command
    if cmd == "router":
        if args.listen:
            o["router.listen"] = args.listen
    elif cmd == "env":
        name = args.env_name
        if args.form is not None:
            if not args.target or args.env_name:
                raise ConfigError(f"rtmba env {args.form} takes one "
                                  f"{'TARGET' if args.form == 'serve' else 'ID'} and no --name")
            name = args.target
            if args.form == "gym" and not name.lower().startswith("gym:"):
                name = f"gym:{name}"
        elif args.target:
            raise ConfigError(f"unexpected {args.target!r}; use rtmba env serve TARGET or "
                              "rtmba env gym ID")
        o.update({"env.id": args.id, "env.name": name, "env.mode": args.mode,
                  "env.rate_hz": args.rate, "env.max_steps": args.max_steps,
                  "env.episodes": args.episodes, "env.seed": args.seed,
                  "env.episodes_file": args.episodes_file})
        options = user_env_options(args)
        if options:
            o["env.options"] = options
        if args.seeds:
            o["env.seeds_file"] = str(Path(args.seeds).resolve())
    elif cmd == "actor":
        o.update({"actor.id": args.id, "actor.env_id": args.env_id, "actor.rate_hz": args.rate,
                  "actor.rollouts": args.rollouts, "actor.seed": args.seed})
    elif cmd == "learner":
        o.update({"learner.id": args.id, "actor.env_id": args.env_id,
                  "learner.agent": args.agent, "learner.seed": args.seed})
        if args.shard is not None:
            o["learner.shard"], o["learner.shards"] = args.shard
    elif cmd == "planner":
        o.update({"planner.id": args.id, "actor.env_id": args.env_id,
                  "planner.algorithm": args.algorithm, "planner.seed": args.seed})
    return load(args.config, o)


def run_service(args: argparse.Namespace) -> int:
    cfg = service_config(args)
    run, bus, run_dir = cfg.run.name, cfg.bus, cfg.run.dir
    if args.command == "router":
        from services.router import serve as serve_router

        serve_router(cfg.router)
    elif args.command == "env":
        from services.env.registry import make_env
        from services.env.service import serve as serve_env

        env = make_env(cfg.env.name, cfg.env.options, cfg.env.seed)
        serve_env(env, cfg.env, run, bus, run_dir)
    elif args.command == "actor":
        from services.actor.service import serve as serve_actor

        serve_actor(cfg.actor, run, bus, run_dir)
    elif args.command == "learner":
        from services.learner.service import serve as serve_learner

        serve_learner(cfg.learner, cfg.actor.env_id, run, bus, run_dir)
    elif args.command == "planner":
        from services.planner.service import serve as serve_planner

        # Root-parallel planners share the actor's budget: K rollouts from P planners.
        rollouts = (None if cfg.actor.rollouts is None
                    else -(-cfg.actor.rollouts // cfg.run.planners))
        serve_planner(cfg.planner, cfg.actor.env_id, run, bus, run_dir, 1.0 / cfg.actor.rate_hz,
                      rollouts, cfg.actor.budget_timeout_s)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # The harness commands have their own parsers.
    if argv and argv[0] == "experiment":
        from rtmba.experiment import main as experiment_main

        return experiment_main(argv[1:])
    if argv and argv[0] == "reproduce":
        from rtmba.reproduce import main as reproduce_main

        return reproduce_main(argv[1:])
    if argv and argv[0] == "plot":
        from rtmba.plots import main as plot_main

        return plot_main(argv[1:])
    if argv and argv[0] == "summary":
        from rtmba.report import main as summary_main

        return summary_main(argv[1:])
    if argv and argv[0] == "heatmap":
        from rtmba.heatmap import main as heatmap_main

        return heatmap_main(argv[1:])
    if argv and argv[0] == "agents":
        from rtmba.agents_cli import main as agents_main

        return agents_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            from deploy.run_config import run_from_args

            return run_from_args(args)
        return run_service(args)
    except ConfigError as exc:
        print(f"rtmba: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        # Bad option values found while building parts (env options, models).
        print(f"rtmba: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
