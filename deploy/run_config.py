"""``rtmba run``'s flags turned into one checked configuration, then run on the bus or locally.

Everything is checked here, before any process starts: the config file and flags (unknown
keys named with the closest valid one), the env and its options, the seeds file, and the
agent's parts with their options against the env (:func:`services.agents.resolve`). The run
directory's ``config.toml`` holds the result, every agent option resolved.
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path
from typing import Any

from deploy.check_apart import checked_apart
from deploy.config_check import checked
from deploy.local import LocalRun
from deploy.supervisor import Supervisor, free_port
from rtmba.env_flags import user_env_options
from services.agents import agent as registry_agent
from shared.config import ConfigError, build, load
from shared.options import OptionError

# Flags that may go with --resume: the run's config.toml decides everything else.
RESUME_ALLOWED = {"episodes", "timeout", "quiet", "resume", "local"}
# A --local run is budgeted: K planning updates per action unless --rollouts says.
LOCAL_ROLLOUTS = 100
# Sections --set may reach (the agent's options have --learner-opt and --planner-opt).
SETTABLE = ("run", "env", "actor", "learner", "planner")


def default_run_dir(env: str, agent: str, local: bool = False) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{stamp}-{env}-{agent}{'-local' if local else ''}"


def _settings(pairs: list[tuple[str, str]]) -> dict[str, dict[str, str]]:
    """``--set SECTION.KEY=VALUE`` pairs by section; ConfigError for a section no flag
    reaches."""
    out: dict[str, dict[str, str]] = {}
    for dotted, value in pairs:
        section, sep, key = dotted.partition(".")
        if not sep or not key or section not in SETTABLE:
            raise ConfigError(f"--set {dotted}={value}: expected SECTION.KEY=VALUE with SECTION "
                              f"one of {', '.join(SETTABLE)} (agent options: --learner-opt, "
                              "--planner-opt)")
        out.setdefault(section, {})[key] = value
    return out


def run_from_args(args: argparse.Namespace) -> int:
    if getattr(args, "resume", None):
        return resume_from_args(args)
    base = load(args.config)
    env_name = args.env or base.env.name
    agent_name = args.agent or base.run.agent
    try:
        entry = registry_agent(agent_name)
    except OptionError as exc:
        raise ConfigError(f"--agent: {exc}") from None
    local = bool(getattr(args, "local", False))
    if local and args.rate is not None:
        raise ConfigError("--local runs budgeted (--rollouts K): real time at --rate needs the "
                          "bus; drop --local or --rate")
    run_dir = (Path(args.run_dir) if args.run_dir
               else default_run_dir(re.sub(r"[^A-Za-z0-9_.\-]", "-", env_name), agent_name,
                                    local))
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError(f"--run-dir {run_dir} exists and is not empty; choose a new directory")
    name = args.name or re.sub(r"[^A-Za-z0-9_.\-]", "-", run_dir.name)[-64:] or "run"
    data = base.model_dump(exclude_none=True)
    # --set first: the dedicated flags below win over it.
    for section, values in _settings(getattr(args, "set", []) or []).items():
        data[section].update(values)
    o: dict[str, Any] = {
        "run.name": name, "run.dir": str(run_dir.resolve()), "run.agent": agent_name,
        "env.name": env_name, "learner.agent": agent_name,
        "actor.exploration": args.exploration or (
            entry.exploration if data["actor"].get("exploration", "greedy") == "greedy"
            else None),
        "run.episodes": args.episodes, "env.episodes": args.episodes or data["run"].get(
            "episodes", base.run.episodes),
        "env.total_steps": getattr(args, "steps", None),
        "actor.rate_hz": args.rate,
        "actor.rollouts": args.rollouts or (LOCAL_ROLLOUTS if local and not data["actor"].get(
            "rollouts") else None),
        "env.max_steps": args.max_steps, "env.mode": args.env_mode, "env.rate_hz": args.env_rate,
        "run.timeout_s": args.timeout,
        "run.actors": getattr(args, "actors", None),
        "run.planners": getattr(args, "planners", None),
        "run.learner_shards": getattr(args, "learner_shards", None),
    }
    if getattr(args, "steps", None) and not args.episodes:
        o["env.episodes"] = None  # the step budget ends the run
        data["env"].pop("episodes", None)
    options = user_env_options(args)
    if options:
        o["env.options"] = options
    if args.seeds:
        o["env.seeds_file"] = str(Path(args.seeds).resolve())
    if args.seed is not None:
        for section in ("run", "env", "actor", "learner", "planner"):
            o[f"{section}.seed"] = args.seed
    if not local and (args.port is not None or base.router.listen == ["tcp/127.0.0.1:7447"]):
        port = args.port if args.port is not None else free_port()
        o["router.listen"] = [f"tcp/127.0.0.1:{port}"]
        o["bus.connect"] = [f"tcp/127.0.0.1:{port}"]
    for dotted, value in o.items():
        if value is None:
            continue
        section, key = dotted.split(".")
        data[section][key] = value
    data["learner"]["options"] = {**data["learner"].get("options", {}),
                                  **dict(getattr(args, "learner_opt", []) or [])}
    data["planner"]["options"] = {**data["planner"].get("options", {}),
                                  **dict(getattr(args, "planner_opt", []) or [])}
    config = build(data, "rtmba run")
    if local and (config.run.actors > 1 or config.run.planners > 1):
        raise ConfigError(f"--local runs one actor and one planner in one process; "
                          f"{config.run.actors} actors and {config.run.planners} planners need "
                          "the bus: drop --local (or set run.actors and run.planners to 1)")
    if local and config.run.learner_shards > 1:
        raise ConfigError(f"--local runs one learner in one process; {config.run.learner_shards} "
                          "learner shards need the bus: drop --local or --learner-shards")
    # The agent's own planner, unless a flag or the file chose one its model suits.
    chosen = (getattr(args, "planner", None)
              or _settings(getattr(args, "set", []) or []).get("planner", {}).get("algorithm")
              or (base.planner.algorithm if "algorithm" in base.planner.model_fields_set
                  else None))
    # On the bus the supervisor outlives every check: it checks in a child process.
    config, why = checked(config, chosen) if local else checked_apart(config, chosen)
    run_dir.mkdir(parents=True, exist_ok=True)
    per_action = ("one update" if entry.planner_name is None
                  else "one solve" if config.planner.algorithm == "value_iteration"
                  else f"{config.actor.rollouts} planning updates")
    budget = (f"budgeted ({per_action} per action)" if config.actor.rollouts
              else f"real time at {config.actor.rate_hz:g} Hz")
    length = (f"{config.env.total_steps} steps" if config.env.total_steps
              else f"{config.env.episodes} episodes")
    where = "in one process" if local else "on the bus"
    own = entry.planner_name
    planned = (f" (planner {config.planner.algorithm}, chosen from the env's description: "
               f"{why})" if own is not None and chosen is None and why else "")
    print(f"rtmba: {agent_name}{planned} on {env_name}, {length}, {budget}, {where}; results "
          f"in {run_dir}", flush=True)
    if local:
        return LocalRun(config, run_dir, quiet=args.quiet).run()
    supervisor = Supervisor(config, run_dir, config.env.episodes, quiet=args.quiet,
                            timeout_s=config.run.timeout_s, total_steps=config.env.total_steps)
    return supervisor.run()


def resume_from_args(args: argparse.Namespace) -> int:
    """Continue a run: same config, same run dir; every service reloads its state."""
    run_dir = Path(args.resume)
    config_path = run_dir / "config.toml"
    if not config_path.exists():
        raise ConfigError(f"--resume {run_dir}: no config.toml there; is it a run directory?")
    given = [k for k, v in vars(args).items()
             if k not in RESUME_ALLOWED | {"command"} and v not in (None, False, [])]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in sorted(given))
        raise ConfigError(f"--resume takes its settings from {config_path}; drop {flags} "
                          "(only --episodes, --timeout and --quiet may be given)")
    if getattr(args, "local", False):
        raise ConfigError("--resume continues a run on the bus from its checkpoints; a --local "
                          "run keeps none (start it again)")
    config = load(config_path)
    episodes = args.episodes or config.env.episodes or config.run.episodes
    data = config.model_dump(exclude_none=True)
    data["env"]["episodes"] = episodes
    data["run"]["dir"] = str(run_dir.resolve())
    if args.timeout is not None:
        data["run"]["timeout_s"] = args.timeout
    if all(e.startswith("tcp/127.0.0.1:") for e in config.router.listen):
        port = free_port()  # the old port may be taken by now
        data["router"]["listen"] = [f"tcp/127.0.0.1:{port}"]
        data["bus"]["connect"] = [f"tcp/127.0.0.1:{port}"]
    config = build(data, str(config_path))
    supervisor = Supervisor(config, run_dir, episodes, quiet=args.quiet,
                            timeout_s=config.run.timeout_s, resume=True,
                            total_steps=config.env.total_steps)
    print(f"rtmba: resuming {run_dir} at episode {supervisor.episode_rows_seen + 1} "
          f"of {episodes}", flush=True)
    return supervisor.run()
