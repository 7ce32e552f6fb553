"""Tables from run directories: cumulative reward over the time-constrained lifetime and
in episode windows, mean and 95% interval across seeds, beside the reference run of the
same settings.

Any mix of ``rtmba run`` directories (on the bus or ``--local``) and
experiment directories (their ``results.csv``) is read; runs are grouped by env, then by
agent and settings (``texplore [nstates10]`` is Mountain Car on 10 bins), so a table never
pools runs of different settings, and each row meets only the reference figures of its
own settings. Writes ``summary.md`` and ``summary.json`` and prints the markdown.

    rtmba summary runs/mc-10hz runs/mc-budgeted [--windows 1-10,11-20] [--lifetime 2000]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rtmba.arg_types import positive_int
from rtmba.reference import load_reference, reference_table
from rtmba.runs import add_run_arguments, runs_of_dirs
from rtmba.summary import LIFETIMES, parse_windows, write_summary


def _windows(text: str) -> list[tuple[int, int]]:
    try:
        return parse_windows(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rtmba summary", description=__doc__.splitlines()[0])
    add_run_arguments(p, out_help="where summary.md and summary.json go",
                      reference_help="no reference figures")
    p.add_argument("--windows", type=_windows, metavar="A-B,...",
                   help="episode windows (default 1-20,21-40,41-60,61-100,... of the fewest "
                        "episodes any run has)")
    p.add_argument("--lifetime", type=positive_int, metavar="STEPS",
                   help="cumulative reward over the first STEPS steps, for every env (default: "
                        "the thesis's lifetime of each env that has one)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    paths = [Path(d) for d in args.dirs]
    runs, code = runs_of_dirs("rtmba summary", paths, args.episodes)
    if code:
        return code
    lifetimes = dict(LIFETIMES)
    if args.lifetime:
        lifetimes = {r.env: args.lifetime for r in runs}
    reference = None if args.no_reference else reference_table(load_reference())
    out = Path(args.out) if args.out else paths[0]
    out.mkdir(parents=True, exist_ok=True)
    md = out / "summary.md"
    seeds = sorted({r.seed for r in runs})
    preamble = [f"{len(runs)} runs from {', '.join(map(str, paths))}; seeds "
                f"{', '.join(map(str, seeds))}.", ""]
    write_summary(md, runs, lifetimes, args.windows, reference, preamble, title="Summary")
    sys.stdout.write(md.read_text())
    print(f"wrote {md} and {md.with_suffix('.json')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
