"""An env's description: built from plain values (:func:`describe`), checked for
consistency (:func:`check_spec`), and what an env produces checked against it
(:func:`observation_problem`, :func:`reward_problem`).

Used by the SDK (``services.env.sdk`` re-exports all of it), by the loader of users' envs
(services/env/plugins.py) and by the env service, which refuses observations that do not
fit. It imports nothing of those, so they all can import it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np
from pydantic import ValidationError

from shared.description import EnvSpec, FeatureSpec, RewardModel
from shared.structure import ActionStructure, ObjectView, check_structure

# Slack for values that went through float arithmetic (a bound computed as 0.1 * 3).
_TOL = 1e-9


class DescriptionError(ValueError):
    """An env description that is wrong or inconsistent; the message names the field."""


def validation_message(exc: ValidationError, where: str) -> str:
    """A pydantic error as one line per problem, each starting with ``where``."""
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
    structure: Sequence[ActionStructure | Mapping[str, Any]] | None = None,
    objects: ObjectView | Mapping[str, Any] | None = None,
    reward_model: RewardModel | Mapping[str, str] | None = None,
) -> EnvSpec:
    """An :class:`EnvSpec` from plain values.

    ``actions``: how many, or their names. ``features``: ``{name: (min, max)}`` in
    state-vector order (a third item, or ``discrete``, says whether a feature takes only
    integer values: ``discrete=True`` for all, ``False`` for none, or the names of those
    that do). ``reward``: (min, max) of the per-step reward; ``reward_continuous``: it is
    real-valued (TEXPLORE then regresses it) rather than a few distinct values.
    ``structure``: per action its dynamic Bayesian network (factored R-Max);
    ``objects``: the state as objects with relations (DOORMAX) — both from
    :mod:`shared.structure`, or the same as plain dicts. ``reward_model``: the reward
    and termination as expressions of a transition (GP-RMAX; :mod:`shared.reward_expr`),
    a :class:`shared.description.RewardModel` or ``{"reward": ..., "terminal": ...}``.
    Raises :class:`DescriptionError` naming the field when something is wrong.
    """
    where = f"describe({name!r})"
    action_names: tuple[str, ...]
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
            raise DescriptionError(validation_message(exc, f"{where}: feature {fname!r}")) from None
    try:
        lo_r, hi_r = reward
    except (TypeError, ValueError):
        raise DescriptionError(f"{where}: reward must be (min, max), got {reward!r}") from None
    dbn = _structure(structure, num_actions, len(specs), where)
    view = _objects(objects, len(specs), where)
    known = _reward_model(reward_model, len(specs), where)
    try:
        spec = EnvSpec(name=name, num_actions=num_actions, action_names=action_names,
                       features=tuple(specs), reward_min=lo_r, reward_max=hi_r,
                       stochastic=stochastic, episodic=episodic,
                       reward_continuous=bool(reward_continuous), structure=dbn,
                       objects=view, reward_model=known)
    except ValidationError as exc:
        raise DescriptionError(validation_message(exc, where)) from None
    return check_spec(spec, where)


def _structure(structure: Any, num_actions: int, dim: int,
               where: str) -> tuple[ActionStructure, ...] | None:
    """``structure`` as checked networks, one per action; DescriptionError naming it."""
    if structure is None:
        return None
    if isinstance(structure, str | Mapping) or not isinstance(structure, Sequence):
        raise DescriptionError(f"{where}: structure must be a list with one network per "
                               f"action, got {type(structure).__name__}")
    nets = []
    for a, entry in enumerate(structure):
        try:
            nets.append(entry if isinstance(entry, ActionStructure)
                        else ActionStructure.model_validate(entry))
        except ValidationError as exc:
            raise DescriptionError(validation_message(exc, f"{where}: structure.{a}")) from None
    try:
        check_structure(tuple(nets), num_actions, dim)
    except ValueError as exc:
        raise DescriptionError(f"{where}: {exc}") from None
    return tuple(nets)


def _objects(objects: Any, dim: int, where: str) -> ObjectView | None:
    """``objects`` as a checked ObjectView; DescriptionError naming the field."""
    if objects is None:
        return None
    try:
        view = objects if isinstance(objects, ObjectView) else ObjectView.model_validate(objects)
    except ValidationError as exc:
        raise DescriptionError(validation_message(exc, f"{where}: objects")) from None
    try:
        view.check(dim)
    except ValueError as exc:
        raise DescriptionError(f"{where}: objects: {exc}") from None
    return view


def _reward_model(model: Any, dim: int, where: str) -> RewardModel | None:
    """``model`` as a checked RewardModel; DescriptionError naming the expression."""
    if model is None:
        return None
    try:
        known = model if isinstance(model, RewardModel) else RewardModel.model_validate(model)
        known.check(dim)
    except ValidationError as exc:
        # An expression's own error already names reward_model.<field>; a missing or
        # misspelt field is named here.
        lines = []
        for item in exc.errors():
            loc = ".".join(str(p) for p in item["loc"])
            msg = item["msg"].removeprefix("Value error, ")
            lines.append(f"{where}: {'reward_model.' + loc + ': ' if loc else ''}{msg}")
        raise DescriptionError("\n".join(lines)) from None
    except ValueError as exc:
        raise DescriptionError(f"{where}: {exc}") from None
    return known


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
