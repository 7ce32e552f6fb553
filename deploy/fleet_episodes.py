"""A fleet's combined ``episodes.csv``, merged from each actor's own file.

Each env of a fleet writes ``episodes-<actor>.csv`` (its own episode numbers and step
counts). The supervisor appends every new row to ``episodes.csv`` in the order it sees them,
numbering episodes across the fleet and counting ``total_steps`` as the fleet's experiences
so far, with the row's ``actor`` and its ``actor_episode``: the learning curve against total
experience that a fleet is judged by. On resume the combined file says how far each actor's
file was merged.
"""

from __future__ import annotations

import csv
from pathlib import Path

COLUMNS = ["episode", "reward", "steps", "wall_s", "terminal", "total_steps", "actor",
           "actor_episode"]


def actor_episodes_name(actor_id: str) -> str:
    return f"episodes-{actor_id}.csv"


class FleetEpisodes:
    def __init__(self, run_dir: Path, actor_ids: list[str]) -> None:
        self.run_dir = run_dir
        self.actor_ids = actor_ids
        self.path = run_dir / "episodes.csv"
        self.merged = {a: 0 for a in actor_ids}
        self.rows = 0
        self.total_steps = 0
        if self.path.exists():
            with self.path.open() as fh:
                for row in csv.DictReader(fh):
                    if not row.get("total_steps"):
                        continue  # a row cut by a crash mid-write
                    self.rows += 1
                    self.total_steps = int(row["total_steps"])
                    actor = row.get("actor", "")
                    if actor in self.merged:
                        self.merged[actor] = max(self.merged[actor], int(row["actor_episode"]))

    def merge(self) -> int:
        """Appends the rows the actors' files gained since the last call; returns how many."""
        new: list[list[object]] = []
        for actor in self.actor_ids:
            path = self.run_dir / actor_episodes_name(actor)
            if not path.exists():
                continue
            with path.open() as fh:
                rows = [r for r in csv.DictReader(fh) if r.get("total_steps")]
            for row in rows[self.merged[actor]:]:
                self.rows += 1
                self.total_steps += int(row["steps"])
                new.append([self.rows, row["reward"], row["steps"], row["wall_s"],
                            row["terminal"], self.total_steps, actor, row["episode"]])
            self.merged[actor] = len(rows)
        if new:
            fresh = not self.path.exists()
            with self.path.open("a", newline="") as fh:
                writer = csv.writer(fh)
                if fresh:
                    writer.writerow(COLUMNS)
                writer.writerows(new)
        return len(new)
