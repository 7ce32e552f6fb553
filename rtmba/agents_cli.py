"""``rtmba agents``: every agent, its parts and each part's options, from the registry."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from services.agents import AGENTS, LEARNERS, PLANNERS, Agent, load_part
from shared.options import describe


def _presets(entry: Agent) -> str:
    parts = [f"learner.{k}={v}" for k, v in entry.learner_options.items()]
    parts += [f"planner.{k}={v}" for k, v in entry.planner_options.items()]
    return ", ".join(parts)


def _option_lines(part: type) -> list[str]:
    lines = []
    for row in describe(part.Options):
        limits = f" [{row.limits}]" if row.limits else ""
        lines.append(f"    {row.name} = {row.default}  ({row.type}{limits})")
        lines.append(f"        {row.doc}")
    return lines


def agents_text(names: Sequence[str] = (), options: bool = True) -> str:
    out = []
    for entry in AGENTS.values():
        if names and entry.name not in names:
            continue
        planner = entry.planner.name if entry.planner else "none (the learner publishes "\
            "its action values)"
        out.append(f"{entry.name}: {entry.summary}")
        out.append(f"  learner {entry.learner.name}, planner {planner}, actor exploration "
                   f"{entry.exploration}" + (f"; presets {_presets(entry)}"
                                             if _presets(entry) else ""))
        if entry.planner_by_env is not None:
            rule = " ".join((entry.planner_by_env.__doc__ or "").split())
            out.append(f"  with no planner named and no planner option set: {rule}")
        if options:
            out.append(f"  learner.options ({entry.learner.name}):")
            out += _option_lines(entry.learner)
            if entry.planner is not None:
                out.append(f"  planner.options ({entry.planner.name}):")
                out += _option_lines(entry.planner)
        out.append("")
    return "\n".join(out)


def _table(part: type, section: str) -> list[str]:
    doc = (part.Options.__doc__ or "").strip().splitlines()
    lines = [f"\n### {section} for `{part.name}`\n"]
    if doc:
        lines.append(" ".join(s.strip() for s in doc) + "\n")
    lines.append("| key | type | default | limits | meaning |")
    lines.append("|---|---|---|---|---|")
    for row in describe(part.Options):
        kind = row.type.replace("|", "\\|")
        lines.append(f"| `{row.name}` | {kind} | `{row.default}` | {row.limits} | {row.doc} |")
    return lines


def agents_markdown() -> str:
    """The agents and their parts' options, for docs/configuration.md."""
    lines = ["## Agents", "",
             "`run.agent` / `learner.agent` name one of these (`rtmba agents` prints the same). "
             "Each runs a learner and a planner (or none: the learner publishes its action "
             "values) whose options go in `[learner.options]` and `[planner.options]`, or as "
             "`--learner-opt KEY=VALUE` / `--planner-opt KEY=VALUE`. A misspelled or "
             "misplaced option stops `rtmba run` before anything starts, naming the closest "
             "valid one.", "",
             "| agent | learner | planner | actor exploration | what it is |",
             "|---|---|---|---|---|"]
    for entry in AGENTS.values():
        planner = f"`{entry.planner.name}`" if entry.planner else "none"
        lines.append(f"| `{entry.name}` | `{entry.learner.name}` | {planner} | "
                     f"{entry.exploration} | {entry.summary} |")
    for path in LEARNERS.values():
        lines += _table(load_part(path), "learner.options")
    for path in PLANNERS.values():
        lines += _table(load_part(path), "planner.options")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rtmba agents",
                                     description="The agents, their parts and their options.")
    parser.add_argument("names", nargs="*", metavar="AGENT", help="only these agents")
    parser.add_argument("--brief", action="store_true", help="one line each, no options")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in AGENTS]
    if unknown:
        from services.agents import agent

        try:
            agent(unknown[0])
        except ValueError as exc:
            print(f"rtmba agents: error: {exc}", file=sys.stderr)
            return 2
    print(agents_text(args.names, options=not args.brief), end="")
    return 0
