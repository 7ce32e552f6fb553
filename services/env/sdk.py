"""Bring your own environment: the few things a user's env needs from rtmba.

A user's env is a class with ``reset``/``step`` and a ``spec`` (see
:class:`services.env.base.Environment`), or any gymnasium env. This module builds the spec
concisely (:func:`describe`), serves an env on the bus in one call (:func:`serve`), reads a
seed-experience file (:func:`read_seeds`) and checks what an env produces against its spec
(:func:`observation_problem`, used by the env service)::

    from services.env.sdk import Environment, describe, serve

    class Corridor(Environment):
        spec = describe("corridor", actions=["left", "right"], features={"cell": (0, 5)},
                        reward=(-1, 10), stochastic=False)
        ...

    serve(Corridor(), run="demo", connect="tcp/127.0.0.1:7447")

See docs/own-env.md for the whole tutorial.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from services.env.base import Environment
from shared.description import EnvSpec, FeatureSpec
from shared.transition import Transition

__all__ = ["Environment", "EnvSpec", "FeatureSpec", "Transition", "DescriptionError",
           "describe", "check_spec", "observation_problem", "reward_problem", "read_seeds",
           "serve"]

_TOL = 1e-9


class DescriptionError(ValueError):
    """An env description that is wrong or inconsistent; the message names the field."""


def _explain(exc: ValidationError, where: str) -> str:
    lines = []
    for item in exc.errors():
        loc = ".".join(str(p) for p in item["loc"])
        msg = item["msg"].removeprefix("Value error, ")
        lines.append(f"{where}: {loc + ': ' if loc else ''}{msg}")
    return "\n".join(lines)


FeatureArg = tuple[float, float] | tuple[float, float, bool] | FeatureSpec


def describe(
    name: str,
    *,
    actions: int | Sequence[str],
    features: Mapping[str, FeatureArg] | Sequence[FeatureSpec],
    reward: tuple[float, float],
    discrete: bool | Collection[str] = True,
    stochastic: bool = True,
    episodic: bool = True,
    reward_continuous: bool = False,
) -> EnvSpec:
    """An :class:`EnvSpec` from plain values.

    ``actions``: how many, or their names. ``features``: ``{name: (min, max)}`` in
    state-vector order (a third item, or ``discrete``, says whether a feature takes only
    integer values: ``discrete=True`` for all, ``False`` for none, or the names of those
    that do). ``reward``: (min, max) of the per-step reward; ``reward_continuous``: it is
    real-valued (TEXPLORE then regresses it) rather than a few distinct values. Raises
    :class:`DescriptionError` naming the field when something is wrong.
    """
    where = f"describe({name!r})"
    if isinstance(actions, int) and not isinstance(actions, bool):
        num_actions, action_names = actions, ()
    elif isinstance(actions, Sequence) and not isinstance(actions, str):
        num_actions, action_names = len(actions), tuple(str(a) for a in actions)
    else:
        raise DescriptionError(f"{where}: actions must be a count or a list of names, "
                               f"got {actions!r}")
    if num_actions < 1:
        raise DescriptionError(f"{where}: actions: an env needs at least one action, "
                               f"got {num_actions}")
    specs: list[FeatureSpec] = []
    items: list[tuple[str, Any]]
    if isinstance(features, Mapping):
        items = list(features.items())
    else:
        items = [(getattr(f, "name", "?"), f) for f in features]
    if not items:
        raise DescriptionError(f"{where}: features: an env needs at least one feature")
    if isinstance(discrete, Collection) and not isinstance(discrete, str | bool):
        unknown = set(discrete) - {n for n, _ in items}
        if unknown:
            raise DescriptionError(f"{where}: discrete names {sorted(unknown)}, which are not "
                                   "features")
    for fname, value in items:
        if isinstance(value, FeatureSpec):
            specs.append(value)
            continue
        try:
            lo, hi, *rest = value
        except (TypeError, ValueError):
            raise DescriptionError(f"{where}: feature {fname!r}: expected (min, max) or "
                                   f"(min, max, discrete), got {value!r}") from None
        if rest:
            is_discrete = bool(rest[0])
        elif isinstance(discrete, bool):
            is_discrete = discrete
        else:
            is_discrete = fname in discrete
        try:
            specs.append(FeatureSpec(name=fname, min=lo, max=hi, discrete=is_discrete))
        except ValidationError as exc:
            raise DescriptionError(_explain(exc, f"{where}: feature {fname!r}")) from None
    try:
        lo_r, hi_r = reward
    except (TypeError, ValueError):
        raise DescriptionError(f"{where}: reward must be (min, max), got {reward!r}") from None
    try:
        spec = EnvSpec(name=name, num_actions=num_actions, action_names=action_names,
                       features=tuple(specs), reward_min=lo_r, reward_max=hi_r,
                       stochastic=stochastic, episodic=episodic,
                       reward_continuous=bool(reward_continuous))
    except ValidationError as exc:
        raise DescriptionError(_explain(exc, where)) from None
    return check_spec(spec, where)


def check_spec(spec: Any, where: str = "env description") -> EnvSpec:
    """``spec`` checked for consistency beyond what EnvSpec checks itself; raises
    :class:`DescriptionError` naming the field."""
    if not isinstance(spec, EnvSpec):
        raise DescriptionError(f"{where}: spec must be an EnvSpec (services.env.sdk.describe "
                               f"builds one), got {type(spec).__name__}")
    for i, f in enumerate(spec.features):
        if f.discrete and (f.min != round(f.min) or f.max != round(f.max)):
            raise DescriptionError(
                f"{where}: features.{i} ({f.name}): a discrete feature takes integer values, "
                f"so its bounds must be integers, got [{f.min}, {f.max}] (or set "
                "discrete=False)")
    return spec


def observation_problem(spec: EnvSpec, state: Any, reward: Any = None) -> str | None:
    """What is wrong with an env's ``state`` (and ``reward``, unless None) against
    ``spec``, naming the field; None when they fit."""
    try:
        values = np.asarray(state, dtype=np.float64)
    except (TypeError, ValueError):
        return f"state is not a vector of numbers: {str(state)[:80]}"
    if values.shape != (spec.dim,):
        return (f"state has shape {values.shape} ({values.size} values), the description "
                f"has {spec.dim} features ({', '.join(f.name for f in spec.features[:8])}"
                f"{', ...' if spec.dim > 8 else ''})")
    for i, (f, x) in enumerate(zip(spec.features, values, strict=True)):
        if not math.isfinite(x):
            return f"feature {i} ({f.name}) = {x} is not finite"
        if x < f.min - _TOL or x > f.max + _TOL:
            return f"feature {i} ({f.name}) = {x:.6g} is outside its range [{f.min:g}, {f.max:g}]"
        if f.discrete and abs(x - round(x)) > _TOL:
            return f"feature {i} ({f.name}) = {float(x)!r} is not an integer, but it is discrete"
    return None if reward is None else reward_problem(spec, reward)


def reward_problem(spec: EnvSpec, reward: Any) -> str | None:
    """What is wrong with a reward against ``spec``'s reward range; None when it fits."""
    try:
        r = float(reward)
    except (TypeError, ValueError):
        return f"reward is not a number: {reward!r}"
    if not math.isfinite(r):
        return f"reward = {r} is not finite"
    slack = _TOL * max(1.0, spec.reward_range)
    if r < spec.reward_min - slack or r > spec.reward_max + slack:
        return f"reward = {r:.6g} is outside its range [{spec.reward_min:g}, {spec.reward_max:g}]"
    return None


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


def serve(
    env: Any,
    *,
    run: str = "default",
    connect: str | Sequence[str] = "tcp/127.0.0.1:7447",
    mode: str = "lockstep",
    rate_hz: float = 10.0,
    max_steps: int = 1000,
    episodes: int | None = None,
    env_id: str = "env0",
    seed: int = 0,
    seeds_file: str | Path | None = None,
    run_dir: str | Path | None = None,
    **gym_options: Any,
) -> None:
    """Serve ``env`` (an rtmba Environment or a gymnasium env) on the bus until stopped
    (SIGINT/SIGTERM) or ``episodes`` are done. Blocks; call it from the main thread.

    ``gym_options`` (``ranges``, ``bins``, ``decode``, ``reward_range``, ...) go to
    :class:`services.env.gym_adapter.GymEnv` when ``env`` is a gymnasium env.
    """
    from services.env.plugins import as_environment
    from services.env.service import serve as serve_env
    from shared.config import BusConfig, EnvConfig

    environment = as_environment(env, gym_options, origin="serve()")
    endpoints = [connect] if isinstance(connect, str) else list(connect)
    cfg = EnvConfig(id=env_id, name=environment.spec.name[:128], mode=mode, rate_hz=rate_hz,
                    max_steps=max_steps, episodes=episodes, seed=seed,
                    seeds_file=str(seeds_file) if seeds_file is not None else None)
    if cfg.seeds_file is not None:
        read_seeds(cfg.seeds_file, environment.spec)  # fail here, not in the service
    serve_env(environment, cfg, run, BusConfig(connect=endpoints),
              str(run_dir) if run_dir is not None else None)
