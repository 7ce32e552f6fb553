"""Built-in environments by name, with their string options (``--env-opt key=value``).

To add an env: write a factory ``(options: dict[str, Any], seed) -> Environment`` and add
``name: (factory, {option: Option(...)})`` to ``_REGISTRY``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from services.env.acrobot import Acrobot
from services.env.base import Environment
from services.env.bicycle import Bicycle
from services.env.cartpole import CartPole
from services.env.carvel import CarVelocity
from services.env.fourrooms import FourRooms
from services.env.fuelworld import FuelWorld
from services.env.lightworld import LightWorld
from services.env.mountaincar import MountainCar
from services.env.pendulum import MAX_STEPS as PENDULUM_MAX_STEPS
from services.env.pendulum import Pendulum
from services.env.puddleworld import PuddleWorld
from services.env.taxi import Taxi
from services.env.tworooms import TwoRooms
from shared.config import parse_bool


def _parse_int(text: str) -> int:
    return int(text.strip())


def _parse_float(text: str) -> float:
    value = float(text.strip())
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError("expected a finite number")
    return value


_PARSERS: dict[type, Callable[[str], Any]] = {
    bool: parse_bool,
    int: _parse_int,
    float: _parse_float,
    str: str.strip,
}


@dataclass(frozen=True)
class Option:
    """One env option: its type (bool, int, float or str) and what it does (for messages and
    ``--help``)."""

    kind: type
    help: str

    def parse(self, value: Any) -> Any:
        # Values normally arrive as CLI strings; already-typed values (from a TOML file)
        # are accepted when they are of the right kind.
        if isinstance(value, str):
            return _PARSERS[self.kind](value)
        if self.kind is bool and isinstance(value, bool):
            return value
        if self.kind is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if self.kind is float and isinstance(value, int | float) and not isinstance(value, bool):
            return _parse_float(str(value))
        if self.kind is str and isinstance(value, str):
            return value.strip()
        raise ValueError(f"expected a {self.kind.__name__}, got {type(value).__name__}")


Factory = Callable[[dict[str, Any], int | None], Environment]


def _make_taxi(opts: dict[str, Any], seed: int | None) -> Environment:
    return Taxi(stochastic=not opts.get("deterministic", False), fickle=opts.get("fickle"),
                seed=seed)


def _stochastic(opts: dict[str, Any]) -> bool:
    return not opts.get("deterministic", False)


def _make_fuelworld(opts: dict[str, Any], seed: int | None) -> Environment:
    return FuelWorld(stochastic=_stochastic(opts), highvar=opts.get("highvar", False),
                     seed=seed)


def _make_mountaincar(opts: dict[str, Any], seed: int | None) -> Environment:
    return MountainCar(stochastic=_stochastic(opts), delay=opts.get("delay", 0), seed=seed,
                       start=opts.get("start", "anywhere"))


def _make_cartpole(opts: dict[str, Any], seed: int | None) -> Environment:
    return CartPole(stochastic=_stochastic(opts), seed=seed)


def _make_carvel(opts: dict[str, Any], seed: int | None) -> Environment:
    # The car simulation has no noise: ``deterministic`` is accepted for uniformity only.
    return CarVelocity(random_targets=opts.get("random_targets", True),
                       lag=opts.get("lag", False), seed=seed)


def _make_lightworld(opts: dict[str, Any], seed: int | None) -> Environment:
    return LightWorld(stochastic=_stochastic(opts), seed=seed)


def _make_tworooms(opts: dict[str, Any], seed: int | None) -> Environment:
    return TwoRooms(stochastic=_stochastic(opts), delay=opts.get("delay", 0), seed=seed)


def _make_fourrooms(opts: dict[str, Any], seed: int | None) -> Environment:
    return FourRooms(stochastic=_stochastic(opts), seed=seed)


def _make_puddleworld(opts: dict[str, Any], seed: int | None) -> Environment:
    return PuddleWorld(stochastic=_stochastic(opts), seed=seed)


def _make_pendulum(opts: dict[str, Any], seed: int | None) -> Environment:
    return Pendulum(stochastic=_stochastic(opts),
                    max_steps=opts.get("max_steps", PENDULUM_MAX_STEPS), seed=seed)


def _make_acrobot(opts: dict[str, Any], seed: int | None) -> Environment:
    # The acrobot has no noise: ``deterministic`` is accepted for uniformity only.
    return Acrobot(max_steps=opts.get("max_steps", 0), seed=seed)


def _make_bicycle(opts: dict[str, Any], seed: int | None) -> Environment:
    return Bicycle(stochastic=_stochastic(opts), all_actions=opts.get("all_actions", False),
                   max_steps=opts.get("max_steps", 0), seed=seed)


def _max_steps(default: int) -> Option:
    return Option(int, f"the env ends an episode as truncated after this many steps (0: "
                       f"never; default {default}); the run's --max-steps applies on top")


def _deterministic(what: str) -> Option:
    return Option(bool, f"no noise: {what}")


_REGISTRY: dict[str, tuple[Factory, dict[str, Option]]] = {
    "taxi": (
        _make_taxi,
        {
            "deterministic": Option(bool, "moves always go as intended (also turns off the "
                                          "fickle passenger unless fickle is given)"),
            "fickle": Option(bool, "the passenger may change destination after pickup "
                                   "(default: on when stochastic)"),
        },
    ),
    "fuelworld": (
        _make_fuelworld,
        {
            "deterministic": _deterministic("moves always go in the intended direction"),
            "highvar": Option(bool, "high-variance refuel prices: -10 - 5 (col mod 5) on "
                                    "row 20, -13 - 5 (col mod 5) on row 0"),
        },
    ),
    "mountaincar": (
        _make_mountaincar,
        {
            "deterministic": _deterministic("the push is exactly -1, 0 or +1"),
            "delay": Option(int, "the agent observes the state from this many steps ago "
                                 "(default 0)"),
            "start": Option(str, "anywhere (uniform over the state box, the default) or "
                                 "valley (at rest, position in [-0.6, -0.4])"),
        },
    ),
    "cartpole": (
        _make_cartpole,
        {"deterministic": _deterministic("the force is exactly +-10 N")},
    ),
    "carvel": (
        _make_carvel,
        {
            "deterministic": Option(bool, "accepted for uniformity; the car simulation "
                                          "has no noise either way"),
            "lag": Option(bool, "the brake pedal follows its target through a slow, "
                                "hidden motor (actuator delay)"),
            "random_targets": Option(bool, "target and start velocity uniform integers "
                                           "0..11 (default true); false: 2 -> 7 m/s"),
        },
    ),
    "lightworld": (
        _make_lightworld,
        {"deterministic": _deterministic("moves always go in the intended direction")},
    ),
    "tworooms": (
        _make_tworooms,
        {
            "deterministic": _deterministic("moves always go in the intended direction"),
            "delay": Option(int, "each action executes this many steps after it is "
                                 "chosen (default 0)"),
        },
    ),
    "fourrooms": (
        _make_fourrooms,
        {"deterministic": _deterministic("moves always go in the intended direction")},
    ),
    "puddleworld": (
        _make_puddleworld,
        {"deterministic": _deterministic("moves are exactly 0.05, without Gaussian noise")},
    ),
    "pendulum": (
        _make_pendulum,
        {
            "deterministic": _deterministic("the force is exactly -50, 0 or +50 N"),
            "max_steps": _max_steps(PENDULUM_MAX_STEPS),
        },
    ),
    "acrobot": (
        _make_acrobot,
        {
            "deterministic": Option(bool, "accepted for uniformity; the acrobot has no "
                                          "noise either way"),
            "max_steps": _max_steps(0),
        },
    ),
    "bicycle": (
        _make_bicycle,
        {
            "deterministic": _deterministic("the weight shift is exactly -0.02, 0 or "
                                            "+0.02 m"),
            "all_actions": Option(bool, "Randlov & Alstrom's nine actions (every torque "
                                        "with every shift) instead of Lagoudakis & "
                                        "Parr's five (one at a time)"),
            "max_steps": _max_steps(0),
        },
    ),
}

ENV_NAMES: tuple[str, ...] = tuple(sorted(_REGISTRY))

# Options every built-in env takes besides its own.
_COMMON: dict[str, Option] = {
    "hints": Option(bool, "give the learner the env's seed experiences before the first "
                          "action (default true; the reference always gives them)"),
    "bins": Option(int, "the agent sees each continuous feature as its bin index 0..N-1 "
                        "(the reference's discretization for --nstates); default off"),
    "bin_align": Option(str, "with bins: 'edges' (default; N bins from min to max) or 'zero' "
                             "(the reference's: bins of width range/N, one centred on 0)"),
}


def env_options(name: str) -> dict[str, Option]:
    """The options ``name`` accepts (raises ValueError for an unknown env)."""
    return _lookup(name)[1]


def _lookup(name: str) -> tuple[Factory, dict[str, Option]]:
    key = name.strip().lower()
    if key not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; available: {', '.join(ENV_NAMES)}")
    factory, own = _REGISTRY[key]
    return factory, {**own, **_COMMON}


def make_env(name: str, options: dict[str, str] | None, seed: int | None) -> Environment:
    """Build env ``name`` with ``options`` parsed per the env's option table.

    ``package.module:factory`` names a user's env (see services/env/plugins.py) and
    ``gym:<ID>`` a gymnasium one.
    """
    if ":" in name:
        from services.env.plugins import load_user_env

        return load_user_env(name, options or {}, seed)
    factory, table = _lookup(name)
    parsed: dict[str, Any] = {}
    for raw_key, value in (options or {}).items():
        key = raw_key.strip().lower()
        if key not in table:
            allowed = ", ".join(sorted(table)) or "(none)"
            raise ValueError(
                f"env {name!r} has no option {raw_key!r}; allowed options: {allowed}"
            )
        option = table[key]
        try:
            parsed[key] = option.parse(value)
        except ValueError as exc:
            raise ValueError(
                f"env {name!r} option {raw_key!r}: cannot parse {value!r} as "
                f"{option.kind.__name__} ({exc})"
            ) from exc
    hints = parsed.pop("hints", True)
    bins = parsed.pop("bins", None)
    align = parsed.pop("bin_align", None)
    if align is not None and bins is None:
        raise ValueError(f"env {name!r} option 'bin_align' needs the 'bins' option")
    env = factory(parsed, seed)
    env.hints_enabled = hints
    if bins is not None:
        if all(f.discrete for f in env.spec.features):
            raise ValueError(f"env {name!r} option 'bins': the env has no continuous "
                             "feature to discretize")
        from services.env.discretized import Discretized

        try:
            env = Discretized(env, bins, align or "edges")
        except ValueError as exc:
            raise ValueError(f"env {name!r} option 'bins': {exc}") from None
    return env
