"""Convert the reference C++ learning curves (the ``*.csv`` files its runner wrote, one per
agent, domain and seed) into benchmarks/reference/curves/ with rtmba's agent and env names
and one column layout:

    episode,reward,steps,steps_estimated,wall_s

``steps`` is the measured step count where the reference's runner printed it, else the
wall-clock estimate (about 10 steps per second at 10 Hz; ``steps_estimated`` = 1), else
empty. Light World is continuing: its file keeps one row per step (step, reward,
cumulative_reward, wall_s).

    python benchmarks/reference/convert.py SOURCE_DIR
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent
AGENTS = {"qlearner": "qlearning", "texplore": "texplore", "rmax": "rmax"}
# Reference domain (and run options) -> rtmba env name and variant suffix.
ENVS = {
    "taxi": "taxi", "taxi-actrate100": "taxi-rate100hz", "fuelworld": "fuelworld",
    "mcar": "mountaincar", "mcar-nstates10": "mountaincar-nstates10",
    "mcar-delay2": "mountaincar-delay2", "cartpole": "cartpole",
    "carrandom": "carvel-random", "carrandom-lag": "carvel-random-lag",
    "lightworld-v1n3": "lightworld-v1n3", "tworooms-delay2-hist2": "tworooms-delay2-hist2",
}


def convert(src: Path, dst_dir: Path) -> Path:
    agent, rest = src.stem.split("_", 1)
    domain, seed = rest.rsplit("_", 1)
    dst = dst_dir / f"{AGENTS[agent]}_{ENVS[domain]}_{seed}.csv"
    with src.open() as fh:
        rows = list(csv.DictReader(fh))
    with dst.open("w", newline="") as out:
        w = csv.writer(out)
        if "step" in rows[0]:
            w.writerow(["step", "reward", "cumulative_reward", "wall_s"])
            for r in rows:
                w.writerow([r["step"], r["reward"], r["cumulative_reward"], r["end_time_s"]])
            return dst
        w.writerow(["episode", "reward", "steps", "steps_estimated", "wall_s"])
        for r in rows:
            if r.get("steps"):
                steps, est = r["steps"], 0
            elif r.get("est_steps_from_wallclock"):
                steps, est = r["est_steps_from_wallclock"], 1
            else:
                steps, est = "", ""
            w.writerow([r["episode"], r["reward"], steps, est, r["end_time_s"]])
    return dst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Convert the reference C++ learning curves "
                                                 "into benchmarks/reference/curves/.")
    parser.add_argument("source_dir", type=Path,
                        help="directory of the reference runner's <agent>_<domain>_<seed>.csv")
    src_dir = parser.parse_args(argv).source_dir
    if not src_dir.is_dir():
        parser.error(f"{src_dir} is not a directory")
    out = HERE / "curves"
    out.mkdir(exist_ok=True)
    for src in sorted(src_dir.glob("*.csv")):
        print(convert(src, out).relative_to(HERE))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
