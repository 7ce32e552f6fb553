"""Typed options of an agent's parts: one frozen dataclass per part, declared once.

A part (a model learner, a planner) declares its options as a frozen dataclass whose fields
carry a one-line doc and their limits (:func:`option`). Everything else is derived from
that class: reading a TOML table or ``KEY=VALUE`` flags (:func:`parse`, which converts text,
checks limits and names the closest valid key for a misspelled one), the resolved values
written to a run's ``config.toml`` (:func:`as_table`), and the listings of ``rtmba agents``
and ``docs/configuration.md`` (:func:`describe`).
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

_TRUE = frozenset({"true", "1", "yes", "on"})
_FALSE = frozenset({"false", "0", "no", "off"})
_NONE = frozenset({"none", "null", ""})


def parse_bool(text: str) -> bool:
    """A boolean given as text; ValueError for anything but the usual spellings."""
    t = text.strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    raise ValueError(f"expected one of {', '.join(sorted(_TRUE | _FALSE))}")


def option(default: Any, doc: str, *, ge: float | None = None, gt: float | None = None,
           le: float | None = None, lt: float | None = None) -> Any:
    """A dataclass field with its one-line doc and numeric limits (checked by :func:`parse`)."""
    limits = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}
    return dataclasses.field(default=default, metadata={"doc": doc, "limits": limits})


class OptionError(ValueError):
    """An option a person must fix; the message names the key and says why."""


def close_match(word: str, candidates: typing.Iterable[str]) -> str | None:
    """The candidate closest to ``word`` (a misspelling), or None when nothing is close."""
    found = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return found[0] if found else None


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=False)


def _union_args(tp: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return typing.get_args(tp)
    return None


def _convert(value: Any, tp: Any) -> Any:
    """``value`` (from TOML, or text from a flag) as type ``tp``; ValueError if it is not."""
    args = _union_args(tp)
    if args is not None:
        if type(None) in args and (value is None or (isinstance(value, str)
                                                     and value.strip().lower() in _NONE)):
            return None
        errors = []
        for member in (a for a in args if a is not type(None)):
            try:
                return _convert(value, member)
            except (TypeError, ValueError) as exc:
                errors.append(str(exc))
        raise ValueError(" or ".join(errors))
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ValueError(f"{value!r} is not one of {', '.join(map(str, allowed))}")
        return value
    if origin in (list, tuple):
        (item,) = typing.get_args(tp)[:1]
        if isinstance(value, str):
            parts = [p for p in value.strip("[]() ").split(",") if p.strip()]
            if len(parts) < 2:
                raise ValueError(f"{value!r} is not a list")
            value = parts
        if not isinstance(value, list | tuple):
            raise ValueError(f"{value!r} is not a list")
        return tuple(_convert(v, item) for v in value)
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str):
            return parse_bool(value)
        raise ValueError(f"{value!r} is not true or false")
    if tp is int:
        if isinstance(value, bool):
            raise ValueError(f"{value!r} is not a whole number")
        if isinstance(value, str):
            value = value.strip()
            try:
                return int(value)
            except ValueError:
                raise ValueError(f"{value!r} is not a whole number") from None
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, int):
            return value
        raise ValueError(f"{value!r} is not a whole number")
    if tp is float:
        if isinstance(value, bool):
            raise ValueError(f"{value!r} is not a number")
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                raise ValueError(f"{value!r} is not a number") from None
        if isinstance(value, int | float):
            return float(value)
        raise ValueError(f"{value!r} is not a number")
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{value!r} is not text")
        return value
    raise TypeError(f"option type {tp!r} is not supported")


def _check_limits(name: str, value: Any, limits: Mapping[str, float]) -> None:
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if v is None or isinstance(v, bool) or not isinstance(v, int | float):
            continue
        for kind, bound in limits.items():
            ok = {"ge": v >= bound, "gt": v > bound, "le": v <= bound, "lt": v < bound}[kind]
            if not ok:
                words = {"ge": "at least", "gt": "greater than", "le": "at most",
                         "lt": "less than"}[kind]
                raise ValueError(f"{v!r} must be {words} {bound:g}")


def parse(cls: type, raw: Mapping[str, Any] | None, section: str, owner: str,
          elsewhere: Mapping[str, str] | None = None) -> Any:
    """``raw`` (a TOML table or ``KEY=VALUE`` pairs) as an instance of the options class
    ``cls``; OptionError naming ``section.key`` for an unknown key (with the closest valid
    one, or where the key belongs: ``elsewhere`` maps such keys to a hint), a value of the
    wrong type or out of its limits, or a combination the class refuses."""
    raw = dict(raw or {})
    names = {f.name: f for f in dataclasses.fields(cls)}
    hints = _hints(cls)
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in names:
            hint = (elsewhere or {}).get(key)
            if hint is not None:
                raise OptionError(f"{section}.{key}: not an option of {owner}; {hint}")
            near = close_match(key, names)
            said = f"; did you mean {near!r}?" if near else ""
            raise OptionError(f"{section}.{key}: unknown option for {owner}{said} "
                              f"(options: {', '.join(sorted(names))})")
        try:
            converted = _convert(value, hints[key])
            _check_limits(key, converted, names[key].metadata.get("limits", {}))
        except ValueError as exc:
            raise OptionError(f"{section}.{key}: {exc}") from None
        values[key] = converted
    try:
        return cls(**values)
    except ValueError as exc:
        raise OptionError(f"{section}: {exc}") from None


def as_table(options: Any) -> dict[str, Any]:
    """The options as a TOML-ready table: every field, None values left out."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(options):
        value = getattr(options, f.name)
        if value is None:
            continue
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


@dataclass(frozen=True)
class OptionDoc:
    name: str
    type: str
    default: str
    limits: str
    doc: str


def _type_name(tp: Any) -> str:
    args = _union_args(tp)
    if args is not None:
        return " | ".join(_type_name(a) for a in args)
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp)).replace("'", '"')
    if origin in (list, tuple):
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    if tp is type(None):
        return "none"
    return getattr(tp, "__name__", str(tp))


def describe(cls: type) -> list[OptionDoc]:
    """Each option of ``cls``: name, type, default, limits, doc (for listings and docs)."""
    hints = _hints(cls)
    words = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}
    rows = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        shown = "none" if default is None else (
            str(default).lower() if isinstance(default, bool) else
            ",".join(map(str, default)) if isinstance(default, tuple) else str(default))
        limits = ", ".join(f"{words[k]} {v:g}" for k, v in f.metadata.get("limits", {}).items())
        rows.append(OptionDoc(f.name, _type_name(hints[f.name]), shown, limits,
                              f.metadata.get("doc", "")))
    return rows


def resolved(options: Any, **values: Any) -> None:
    """Fill derived defaults of a frozen options instance (call from ``__post_init__``)."""
    for key, value in values.items():
        object.__setattr__(options, key, value)


def keyword_arguments(options: Any) -> dict[str, Any]:
    """The options as keyword arguments of a constructor (tuples as lists)."""
    return {f.name: list(v) if isinstance(v := getattr(options, f.name), tuple) else v
            for f in dataclasses.fields(options)}
