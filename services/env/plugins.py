"""Loading a user's environment by name (``rtmba env serve NAME``, ``rtmba run --env NAME``).

- ``package.module:factory`` (or ``path/to/file.py:factory``): ``factory`` is a function
  or an :class:`Environment` subclass, called with the env options as keyword arguments
  (each converted to the type of the parameter's annotation or default) and ``seed=`` when
  it takes one; or it is an Environment instance. What it gives may be an rtmba
  Environment or a gymnasium env (wrapped by :class:`GymEnv`, which takes the adapter
  options below).
- ``gym:<ID>``: ``gymnasium.make(ID)`` wrapped by :class:`GymEnv`.

Adapter options (strings, as ``--env-opt KEY=VALUE`` gives them): ``range.<dim>=LO,HI``,
``bins=N``, ``bins.<dim>=N``, ``decode=taxi`` or ``decode=module:function``,
``reward_range=LO,HI``, ``stochastic=BOOL``, ``clip=BOOL``, ``names=a,b,...``; for
``gym:<ID>`` also ``max_episode_steps=N`` and ``kw.<name>=VALUE`` (keyword arguments of
``gymnasium.make``). ``<dim>`` is a feature name or an index.

Every failure is a ValueError whose message names what was given.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import os
import sys
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from services.env.base import Environment
from services.env.env_spec import DescriptionError, check_spec, validation_message

GYM_PREFIX = "gym:"
_ADAPTER_KEYS = frozenset({"bins", "decode", "reward_range", "stochastic", "clip", "names"})
_ADAPTER_PREFIXES = ("range.", "bins.")
_MAKE_KEYS = frozenset({"max_episode_steps"})
_MAKE_PREFIX = "kw."
_TRUE = frozenset({"true", "1", "yes", "on"})
_FALSE = frozenset({"false", "0", "no", "off"})


class PluginError(ValueError):
    """A user env that cannot be loaded as named; the message says what was given."""


def _a(noun: str) -> str:
    return f"{'an' if noun[:1].lower() in 'aeiou' else 'a'} {noun}"


# -- resolving a name ---------------------------------------------------------------------


def resolve(target: str) -> Any:
    """The object ``package.module:attr`` (or ``file.py:attr``) names."""
    module_name, sep, attr = target.strip().rpartition(":")
    if not sep or not module_name or not attr:
        raise PluginError(f"{target!r} is not package.module:factory "
                          "(e.g. examples.my_env:make), nor gym:<ID>")
    if module_name.endswith(".py"):
        module = _load_file(module_name, target)
    else:
        module = _import(module_name, target)
    obj: Any = module
    for i, part in enumerate(attr.split(".")):
        if not hasattr(obj, part):
            owner = module_name if i == 0 else f"{module_name}:{'.'.join(attr.split('.')[:i])}"
            members = {n: v for n, v in vars(obj).items() if not n.startswith("_")
                       and (inspect.isclass(v) or inspect.isfunction(v))}
            own = getattr(obj, "__name__", None)
            names = sorted(n for n, v in members.items() if getattr(v, "__module__", "") == own)
            names = names or sorted(members)
            defined = f"; it defines: {', '.join(names[:20])}" if names else ""
            raise PluginError(f"{owner!r} has no attribute {part!r} (from {target!r}){defined}")
        obj = getattr(obj, part)
    return obj


def _import(module_name: str, target: str) -> types.ModuleType:
    # Like `python -m`, look in the current directory, so `rtmba run --env mymod:make`
    # finds mymod.py where the user stands.
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if missing and (module_name == missing or module_name.startswith(missing + ".")):
            raise PluginError(
                f"cannot import module {module_name!r} (from {target!r}): no module named "
                f"{missing!r}; is it installed or on PYTHONPATH? (the current directory "
                f"{cwd} is searched too)") from None
        raise PluginError(f"importing module {module_name!r} (from {target!r}) failed: "
                          f"{exc}") from exc
    except Exception as exc:  # noqa: BLE001 - a user's module: say which and what it raised
        raise PluginError(f"importing module {module_name!r} (from {target!r}) raised "
                          f"{type(exc).__name__}: {exc}") from exc


def _load_file(path_text: str, target: str) -> types.ModuleType:
    path = Path(path_text).expanduser()
    if not path.is_file():
        raise PluginError(f"file {path_text!r} (from {target!r}) does not exist")
    name = f"rtmba_user_env_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"cannot load {path_text!r} (from {target!r}) as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001
        sys.modules.pop(name, None)
        raise PluginError(f"loading {path_text!r} (from {target!r}) raised "
                          f"{type(exc).__name__}: {exc}") from exc
    return module


# -- option values ------------------------------------------------------------------------


def _parse_bool(text: Any, what: str) -> bool:
    if isinstance(text, bool):
        return text
    t = str(text).strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    raise PluginError(f"{what}: {text!r} is not a boolean (true/false)")


def _parse_as(kind: Any, value: Any, what: str) -> Any:
    """``value`` (normally a string) as ``kind`` (bool, int, float, str or Optional of one)."""
    if isinstance(kind, str):  # an annotation left as a string
        kind = {"bool": bool, "int": int, "float": float, "str": str}.get(
            kind.replace(" | None", "").replace("None | ", "").strip(), None)
    args = typing.get_args(kind)
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if isinstance(value, str) and value.strip().lower() in {"none", "null"}:
            return None
        kind = rest[0] if len(rest) == 1 else None
    if not isinstance(value, str):
        return value
    if kind is bool:
        return _parse_bool(value, what)
    try:
        if kind is int:
            return int(value.strip())
        if kind is float:
            return float(value.strip())
    except ValueError:
        raise PluginError(f"{what}: {value!r} is not {_a(kind.__name__)}") from None
    if kind is str:
        return value
    return _parse_literal(value)


def _parse_literal(value: str) -> Any:
    """An untyped option: JSON (numbers, true/false, lists) when it parses, else the text."""
    t = value.strip()
    if t.lower() in _TRUE - {"1"} or t.lower() in _FALSE - {"0"}:
        return t.lower() in _TRUE
    try:
        return json.loads(t)
    except ValueError:
        return value


def _parse_range(value: Any, what: str) -> tuple[float, float]:
    from services.env.gym_adapter import parse_range

    if isinstance(value, list | tuple) and len(value) == 2:
        return float(value[0]), float(value[1])
    try:
        return parse_range(str(value))
    except ValueError as exc:
        raise PluginError(f"{what}: {exc}") from None


def _parse_int(value: Any, what: str) -> int:
    try:
        n = int(str(value).strip())
    except ValueError:
        raise PluginError(f"{what}: {value!r} is not a whole number") from None
    return n


def gym_options(options: Mapping[str, Any], origin: str,
                allow_make: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """Adapter options as GymEnv keyword arguments, and ``gymnasium.make`` keyword
    arguments (only when ``allow_make``)."""
    kwargs: dict[str, Any] = {}
    make: dict[str, Any] = {}
    ranges: dict[str, tuple[float, float]] = {}
    bins: dict[str, int] = {}
    for raw_key, value in options.items():
        key = raw_key.strip()
        what = f"{origin} option {raw_key!r}"
        if key.startswith("range."):
            ranges[key.removeprefix("range.")] = _parse_range(value, what)
        elif key.startswith("bins."):
            bins[key.removeprefix("bins.")] = _parse_int(value, what)
        elif key == "bins":
            kwargs["bins"] = _parse_int(value, what)
        elif key == "reward_range":
            kwargs["reward_range"] = _parse_range(value, what)
        elif key in ("stochastic", "clip"):
            kwargs[key] = _parse_bool(value, what)
        elif key == "names":
            kwargs["names"] = [n.strip() for n in str(value).split(",") if n.strip()]
        elif key == "decode":
            kwargs["decode"] = _decoder(str(value), what)
        elif allow_make and key == "max_episode_steps":
            make["max_episode_steps"] = _parse_int(value, what)
        elif allow_make and key.startswith(_MAKE_PREFIX):
            make[key.removeprefix(_MAKE_PREFIX)] = (
                _parse_literal(value) if isinstance(value, str) else value)
        else:
            allowed = ["range.<dim>", "bins", "bins.<dim>", "decode", "reward_range",
                       "stochastic", "clip", "names"]
            if allow_make:
                allowed += ["max_episode_steps", "kw.<make argument>"]
            raise PluginError(f"{origin} has no option {raw_key!r}; allowed: "
                              f"{', '.join(allowed)}")
    if ranges:
        kwargs["ranges"] = ranges
    if bins:
        if "bins" in kwargs:
            raise PluginError(f"{origin}: give bins=N or bins.<dim>=N, not both")
        kwargs["bins"] = bins
    return kwargs, make


def _decoder(text: str, what: str) -> Callable[[int], Any]:
    from services.env.gym_adapter import DECODERS

    if text.strip().lower() in DECODERS:
        return DECODERS[text.strip().lower()]
    if ":" not in text:
        raise PluginError(f"{what}: {text!r} is neither a built-in decoder "
                          f"({', '.join(sorted(DECODERS))}) nor package.module:function")
    fn = resolve(text)
    if not callable(fn):
        raise PluginError(f"{what}: {text!r} is {_a(type(fn).__name__)}, not a function")
    return fn


def _is_adapter_key(key: str) -> bool:
    return key in _ADAPTER_KEYS or key.startswith(_ADAPTER_PREFIXES)


# -- calling the factory ------------------------------------------------------------------


def _parameters(fn: Any) -> tuple[dict[str, inspect.Parameter], dict[str, Any], bool]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return {}, {}, True
    try:
        hints = typing.get_type_hints(fn.__init__ if inspect.isclass(fn) else fn)
    except Exception:  # noqa: BLE001 - unresolvable annotations: fall back to the raw ones
        hints = {}
    params = {n: p for n, p in sig.parameters.items()
              if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    var_kw = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    return params, hints, var_kw


def call_factory(fn: Any, options: Mapping[str, Any], seed: int | None,
                 origin: str) -> tuple[Any, dict[str, Any]]:
    """Call ``fn`` with the options it takes (typed) and ``seed``; returns what it gave
    and the options it did not take (adapter options, for a gymnasium result)."""
    params, hints, var_kw = _parameters(fn)
    kwargs: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for raw_key, value in options.items():
        key = raw_key.strip()
        if key in params or (var_kw and not _is_adapter_key(key)):
            p = params.get(key)
            kind = hints.get(key, p.annotation if p is not None else inspect.Parameter.empty)
            if kind is inspect.Parameter.empty:
                default = p.default if p is not None else inspect.Parameter.empty
                kind = type(default) if default not in (inspect.Parameter.empty, None) else None
            kwargs[key] = _parse_as(kind, value, f"{origin} option {raw_key!r}")
        elif _is_adapter_key(key):
            rest[key] = value
        else:
            takes = ", ".join(n for n in params if n != "seed") or "no options"
            raise PluginError(f"{origin} has no parameter {raw_key!r}; it takes: {takes} "
                              "(gymnasium envs also take the adapter options range.<dim>, "
                              "bins, decode, reward_range, stochastic, clip, names)")
    if "seed" in params and "seed" not in kwargs:
        kwargs["seed"] = seed
    missing = [n for n, p in params.items() if p.default is inspect.Parameter.empty
               and n not in kwargs]
    if missing:
        raise PluginError(f"{origin} needs {', '.join(repr(m) for m in missing)}: give "
                          f"{' '.join(f'--env-opt {m}=VALUE' for m in missing)}")
    try:
        return fn(**kwargs), rest
    except ValidationError as exc:
        raise DescriptionError(validation_message(exc, f"{origin}: bad description")) from None


# -- what the factory gave ----------------------------------------------------------------


def _is_gym_env(obj: Any) -> bool:
    gym = sys.modules.get("gymnasium")
    return gym is not None and isinstance(obj, gym.Env)


def as_environment(obj: Any, adapter_options: Mapping[str, Any] | None = None,
                   origin: str = "env") -> Environment:
    """``obj`` as an rtmba Environment: an Environment as it is (its description checked),
    a gymnasium env wrapped by GymEnv with ``adapter_options`` (GymEnv keyword arguments,
    or option strings as ``--env-opt`` gives them)."""
    adapter_options = dict(adapter_options or {})
    if isinstance(obj, Environment):
        if adapter_options:
            raise PluginError(f"{origin}: options {', '.join(sorted(adapter_options))} apply "
                              "to gymnasium envs only, and this is an rtmba Environment")
        try:
            spec = obj.spec
        except ValidationError as exc:
            raise DescriptionError(validation_message(exc, f"{origin}: bad description")) from None
        check_spec(spec, f"{origin}: bad description")
        return obj
    if _is_gym_env(obj):
        from services.env.gym_adapter import GymEnv

        if all(isinstance(v, str) for v in adapter_options.values()):
            kwargs, _ = gym_options(adapter_options, origin, allow_make=False)
        else:
            kwargs = adapter_options  # already GymEnv keyword arguments (Python callers)
        try:
            return GymEnv(obj, **kwargs)
        except TypeError as exc:
            raise PluginError(f"{origin}: {exc}") from None
    if inspect.isclass(obj):
        raise PluginError(f"{origin} is the class {obj.__name__}, not an env: name a factory "
                          "function or an Environment subclass")
    raise PluginError(
        f"{origin} gave {_a(type(obj).__name__)} ({str(obj)[:60]!r}); expected an rtmba "
        "Environment (a subclass of services.env.base.Environment) or a gymnasium.Env")


def load_user_env(name: str, options: Mapping[str, Any], seed: int | None) -> Environment:
    """The env ``name`` names (``package.module:factory`` or ``gym:<ID>``), built with
    ``options``."""
    name = name.strip()
    if name.lower().startswith(GYM_PREFIX):
        return make_gym(name[len(GYM_PREFIX):].strip(), options)
    target = resolve(name)
    if isinstance(target, Environment):
        return as_environment(target, options, origin=name)
    if not callable(target):
        raise PluginError(f"{name!r} is {_a(type(target).__name__)}, not a factory: name a "
                          "function, an Environment subclass or an Environment instance")
    obj, rest = call_factory(target, options, seed, name)
    return as_environment(obj, rest, origin=name)


def make_gym(env_id: str, options: Mapping[str, Any]) -> Environment:
    """``gym:<ID>``: gymnasium.make(ID) wrapped by GymEnv."""
    from services.env.gym_adapter import GymEnv

    if not env_id:
        raise PluginError("gym: needs an env ID, e.g. gym:CartPole-v1")
    origin = f"{GYM_PREFIX}{env_id}"
    kwargs, make = gym_options(options, origin, allow_make=True)
    return GymEnv(env_id, make_kwargs=make, **kwargs)
