"""Seed experience from a file: JSON lines, each checked against the env's description."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from services.env.env_spec import observation_problem, reward_problem
from shared.description import EnvSpec
from shared.transition import Transition

_SEED_FIELDS = {"s", "a", "r", "s2", "terminal"}


def read_seeds(path: str | Path, spec: EnvSpec) -> list[Transition]:
    """Seed transitions from a JSON-lines file, one
    ``{"s": [...], "a": int, "r": float, "s2": [...], "terminal": bool}`` per line (blank
    lines skipped), each checked against ``spec``. Raises ValueError naming the file, the
    line and the field of the first bad one."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"seeds file {path}: cannot read it ({exc.strerror or exc})") from None
    out: list[Transition] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"seeds file {path} line {n}"
        try:
            item = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{where}: not JSON ({exc.msg})") from None
        if not isinstance(item, dict):
            raise ValueError(f"{where}: expected an object with fields "
                             f"{sorted(_SEED_FIELDS)}, got {type(item).__name__}")
        missing = _SEED_FIELDS - item.keys()
        if missing:
            raise ValueError(f"{where}: missing field{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(sorted(missing))}")
        extra = item.keys() - _SEED_FIELDS
        if extra:
            raise ValueError(f"{where}: unknown field{'s' if len(extra) > 1 else ''} "
                             f"{', '.join(sorted(extra))} (allowed: {sorted(_SEED_FIELDS)})")
        a = item["a"]
        if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < spec.num_actions:
            raise ValueError(f"{where}: a = {a!r} is not an action of the env "
                             f"(0..{spec.num_actions - 1})")
        if not isinstance(item["terminal"], bool):
            raise ValueError(f"{where}: terminal must be true or false, got {item['terminal']!r}")
        for key in ("s", "s2"):
            if not isinstance(item[key], list):
                raise ValueError(f"{where}: {key} must be a list of numbers")
            problem = observation_problem(spec, item[key])
            if problem is not None:
                raise ValueError(f"{where}: {key}: {problem}")
        if isinstance(item["r"], bool) or not isinstance(item["r"], int | float):
            raise ValueError(f"{where}: r = {item['r']!r} is not a number")
        problem = reward_problem(spec, item["r"])
        if problem is not None:
            raise ValueError(f"{where}: r: {problem}")
        out.append(Transition(np.asarray(item["s"], dtype=np.float64), a, float(item["r"]),
                              np.asarray(item["s2"], dtype=np.float64), item["terminal"]))
    return out
