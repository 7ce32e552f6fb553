"""A gymnasium env as an rtmba :class:`Environment`.

Supported: ``Discrete`` actions; ``Discrete``, ``MultiDiscrete`` and ``Box`` observations.

- ``Discrete`` observations are one integer feature, or, with ``decode``, the variables a
  user-supplied function decodes them into (``taxi_decode`` is the one for Taxi-v4). The
  decoded features' ranges are found by decoding every value of the space, unless the
  function carries a ``features`` attribute.
- ``MultiDiscrete`` observations are one integer feature per entry.
- ``Box`` observations are flattened, one continuous feature per entry (integer dtypes give
  integer features). A dimension whose bounds are infinite (CartPole-v1's velocities) needs
  a range from the user (``ranges``); values beyond a user-given range are clipped to it
  (``clip=False``: left alone, so the env service refuses them). ``bins`` turns Box
  dimensions into integer features ``0 .. bins-1`` (equal-width bins over the range), which
  tabular agents such as R-Max need.

``terminated`` (a true end of the task) and ``truncated`` (gymnasium's time limit) are kept
apart: the env service turns ``truncated`` into a non-terminal episode end, and applies
the run's own step cap on top.

gymnasium (1.x) is an optional dependency: ``pip install 'rtmba[gym]'``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from services.env.base import Environment
from services.env.discretized import bin_indices
from shared.description import EnvSpec, FeatureSpec

# Bounds at or beyond this are treated as infinite (some envs use float32's max).
_UNBOUNDED = 1e30
# Decoded Discrete spaces up to this size have their ranges found by decoding every value.
_MAX_ENUMERATE = 1_000_000


@dataclass(frozen=True)
class KnownEnv:
    """What gymnasium does not say about an env: feature names, reward bounds, stochastic."""

    names: tuple[str, ...] = ()
    reward_range: tuple[float, float] | None = None
    stochastic: bool = True
    # make() keyword arguments that turn a deterministic env stochastic.
    stochastic_if: tuple[str, ...] = ()


# Keyed by the ID without its version. Rewards bound the per-step reward; where every step
# costs -1 the upper bound is 0, the value of having ended, so R-Max's optimism
# (reward_max / (1 - gamma)) is optimistic.
KNOWN: dict[str, KnownEnv] = {
    "CartPole": KnownEnv(("cart_position", "cart_velocity", "pole_angle",
                          "pole_angular_velocity"), (0.0, 1.0), stochastic=False),
    "MountainCar": KnownEnv(("position", "velocity"), (-1.0, 0.0), stochastic=False),
    "Acrobot": KnownEnv(("cos_theta1", "sin_theta1", "cos_theta2", "sin_theta2",
                         "theta1_velocity", "theta2_velocity"), (-1.0, 0.0), stochastic=False),
    "Taxi": KnownEnv(("state",), (-10.0, 20.0), stochastic=False,
                     stochastic_if=("is_rainy", "fickle_passenger")),
    "FrozenLake": KnownEnv(("cell",), (0.0, 1.0), stochastic=True),
    "CliffWalking": KnownEnv(("cell",), (-100.0, 0.0), stochastic=False,
                             stochastic_if=("is_slippery",)),
}


class GymAdapterError(ValueError):
    """A gymnasium env that cannot be described as given; the message says what to add."""


def require_gymnasium() -> Any:
    try:
        import gymnasium
    except ImportError:
        raise GymAdapterError(
            "gymnasium is not installed; install the optional extra: pip install 'rtmba[gym]' "
            "(or pip install 'gymnasium>=1.0,<2')"
        ) from None
    return gymnasium


def taxi_decode(obs: int) -> tuple[int, int, int, int]:
    """Taxi-v4's observation ``((row * 5 + col) * 5 + passenger) * 4 + destination`` as
    its four variables (passenger 4 = in the taxi)."""
    obs = int(obs)
    destination = obs % 4
    obs //= 4
    passenger = obs % 5
    obs //= 5
    return obs // 5, obs % 5, passenger, destination


taxi_decode.names = ("taxi_row", "taxi_col", "passenger", "destination")  # type: ignore[attr-defined]

# Decoders by short name, for ``decode=taxi`` on the command line.
DECODERS: dict[str, Callable[[int], Sequence[float]]] = {"taxi": taxi_decode}


def _base_id(env_id: str) -> str:
    name = env_id.split("/")[-1]
    return name.rsplit("-v", 1)[0] if "-v" in name else name


def _is_unbounded(x: float) -> bool:
    return not math.isfinite(x) or abs(x) >= _UNBOUNDED


class GymEnv(Environment):
    """Wraps a gymnasium env (or makes one from its ID).

    ``ranges`` and ``bins`` are keyed by dimension index or feature name; ``bins`` may also
    be one int for every Box dimension. ``reward_range`` and ``stochastic`` default to
    what :data:`KNOWN` says about the env; ``reward_range`` is required for other envs.
    ``names`` names the features (default: :data:`KNOWN`'s, else ``x0, x1, ...``).
    """

    def __init__(
        self,
        env: Any,
        *,
        ranges: Mapping[int | str, tuple[float, float]] | None = None,
        bins: int | Mapping[int | str, int] | None = None,
        decode: Callable[[int], Sequence[float]] | None = None,
        reward_range: tuple[float, float] | None = None,
        stochastic: bool | None = None,
        clip: bool = True,
        names: Sequence[str] | None = None,
        make_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        gym = require_gymnasium()
        self._spaces = gym.spaces
        if isinstance(env, str):
            try:
                env = gym.make(env, **dict(make_kwargs or {}))
            except gym.error.Error as exc:
                raise GymAdapterError(f"gymnasium cannot make {env!r}: {exc}") from None
            except TypeError as exc:
                raise GymAdapterError(f"gymnasium cannot make {env!r} with "
                                      f"{dict(make_kwargs or {})}: {exc}") from None
        self.env = env
        env_id = env.spec.id if getattr(env, "spec", None) is not None else type(env).__name__
        self.env_id = env_id
        known = KNOWN.get(_base_id(env_id), KnownEnv())
        self._decode = decode
        self.clip = clip
        self.clipped = 0  # values clipped to a user-given range so far

        # -- actions ------------------------------------------------------------------
        act = env.action_space
        if not isinstance(act, gym.spaces.Discrete):
            raise GymAdapterError(
                f"gym env {env_id}: action_space is {act}; rtmba needs Discrete actions"
            )
        self._action_start = int(act.start)
        num_actions = int(act.n)

        # -- observations ---------------------------------------------------------------
        obs_space = env.observation_space
        default_names = list(names) if names is not None else None
        if isinstance(obs_space, gym.spaces.Discrete):
            self._kind = "discrete"
            features = self._discrete_features(obs_space, decode, default_names, env_id)
        elif decode is not None:
            raise GymAdapterError(f"gym env {env_id}: decode applies to Discrete observations; "
                                  f"observation_space is {obs_space}")
        elif isinstance(obs_space, gym.spaces.MultiDiscrete):
            self._kind = "multidiscrete"
            nvec = np.asarray(obs_space.nvec).ravel()
            start = np.asarray(obs_space.start).ravel()
            fnames = self._names(default_names, known.names, len(nvec), env_id)
            features = [FeatureSpec(name=n, min=float(s), max=float(s + k - 1), discrete=True)
                        for n, s, k in zip(fnames, start, nvec, strict=True)]
        elif isinstance(obs_space, gym.spaces.Box):
            self._kind = "box"
            features = self._box_features(
                obs_space, ranges or {}, bins,
                self._names(default_names, known.names, int(np.prod(obs_space.shape)), env_id),
                env_id)
        else:
            raise GymAdapterError(
                f"gym env {env_id}: observation_space is {type(obs_space).__name__} "
                f"({obs_space}); rtmba supports Discrete, MultiDiscrete and Box"
            )
        if ranges and self._kind != "box":
            raise GymAdapterError(f"gym env {env_id}: ranges apply to Box observations; "
                                  f"observation_space is {obs_space}")
        if bins is not None and self._kind != "box":
            raise GymAdapterError(f"gym env {env_id}: bins apply to Box observations; "
                                  f"observation_space is {obs_space}")

        # -- rewards and the rest ---------------------------------------------------------
        if reward_range is None:
            reward_range = known.reward_range
        if reward_range is None:
            raise GymAdapterError(
                f"gym env {env_id}: its reward range is unknown to rtmba (gymnasium 1.x does "
                "not declare one); give it, e.g. --env-opt reward_range=LO,HI "
                "(GymEnv(..., reward_range=(lo, hi)))"
            )
        if stochastic is None:
            # Bins merge states the env tells apart, so their outcomes vary.
            stochastic = known.stochastic or bins is not None or any(
                bool(v) for k, v in (make_kwargs or {}).items() if k in known.stochastic_if)
        try:
            self._spec = EnvSpec(
                name=f"gym:{env_id}"[:128], num_actions=num_actions, features=tuple(features),
                reward_min=float(reward_range[0]), reward_max=float(reward_range[1]),
                stochastic=bool(stochastic), episodic=True,
            )
        except ValueError as exc:
            raise GymAdapterError(f"gym env {env_id}: {exc}") from None

    # -- building the spec ---------------------------------------------------------------

    @staticmethod
    def _names(given: Sequence[str] | None, known: Sequence[str], n: int,
               env_id: str) -> list[str]:
        if given is not None:
            if len(given) != n:
                raise GymAdapterError(f"gym env {env_id}: {len(given)} feature names for {n} "
                                      "observation dimensions")
            return [str(x) for x in given]
        if len(known) == n:
            return list(known)
        return [f"x{i}" for i in range(n)]

    def _discrete_features(self, space: Any, decode: Callable[[int], Sequence[float]] | None,
                           names: Sequence[str] | None, env_id: str) -> list[FeatureSpec]:
        start, n = int(space.start), int(space.n)
        if decode is None:
            fname = names[0] if names else "state"
            return [FeatureSpec(name=fname, min=float(start), max=float(start + n - 1))]
        given = getattr(decode, "features", None)
        if given is not None:
            out = []
            for f in given:
                out.append(f if isinstance(f, FeatureSpec) else FeatureSpec(
                    name=f[0], min=float(f[1]), max=float(f[2]),
                    discrete=bool(f[3]) if len(f) > 3 else True))
            return out
        if n > _MAX_ENUMERATE:
            raise GymAdapterError(
                f"gym env {env_id}: cannot find the decoded features' ranges of a Discrete "
                f"space of {n} values by decoding each; give the decode function a "
                "'features' attribute: [(name, min, max), ...]"
            )
        try:
            table = np.array([np.asarray(decode(v), dtype=np.float64).ravel()
                              for v in range(start, start + n)])
        except Exception as exc:  # noqa: BLE001 - a user's function: report what it did
            raise GymAdapterError(
                f"gym env {env_id}: decode failed on the observation space's values "
                f"({type(exc).__name__}: {exc}); it must map each int to the same number of "
                "numbers"
            ) from None
        if table.ndim != 2 or table.shape[1] == 0:
            raise GymAdapterError(f"gym env {env_id}: decode must return a non-empty sequence "
                                  "of numbers of the same length for every observation")
        if not np.all(np.isfinite(table)):
            raise GymAdapterError(f"gym env {env_id}: decode returned NaN or infinity")
        dim = table.shape[1]
        fnames = list(names) if names is not None and len(names) == dim else [
            str(x) for x in getattr(decode, "names", ())]
        if len(fnames) != dim:
            fnames = [f"x{i}" for i in range(dim)]
        lows, highs = table.min(axis=0), table.max(axis=0)
        integral = np.all(table == np.round(table), axis=0)
        return [FeatureSpec(name=fnames[i], min=float(lows[i]), max=float(highs[i]),
                            discrete=bool(integral[i])) for i in range(dim)]

    def _box_features(self, space: Any, ranges: Mapping[int | str, tuple[float, float]],
                      bins: int | Mapping[int | str, int] | None, fnames: list[str],
                      env_id: str) -> list[FeatureSpec]:
        low = np.asarray(space.low, dtype=np.float64).ravel()
        high = np.asarray(space.high, dtype=np.float64).ravel()
        dim = low.size
        index = {name: i for i, name in enumerate(fnames)}

        def dim_of(key: int | str, what: str) -> int:
            if isinstance(key, str) and key.strip().lstrip("-").isdigit():
                key = int(key)
            if isinstance(key, int):
                if not 0 <= key < dim:
                    raise GymAdapterError(f"gym env {env_id}: {what} for dimension {key}, but "
                                          f"observations have {dim} dimensions (0..{dim - 1})")
                return key
            if key not in index:
                raise GymAdapterError(f"gym env {env_id}: {what} for {key!r}, which is not a "
                                      f"feature; features: {', '.join(fnames)} (or 0..{dim - 1})")
            return index[key]

        user: dict[int, tuple[float, float]] = {}
        for key, value in ranges.items():
            i = dim_of(key, "range")
            try:
                lo, hi = float(value[0]), float(value[1])
            except (TypeError, ValueError, IndexError):
                raise GymAdapterError(f"gym env {env_id}: range for {fnames[i]} must be two "
                                      f"numbers (lo, hi), got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
                raise GymAdapterError(f"gym env {env_id}: range for {fnames[i]} must be finite "
                                      f"with lo < hi, got ({lo}, {hi})")
            user[i] = (lo, hi)
        missing = [i for i in range(dim)
                   if i not in user and (_is_unbounded(low[i]) or _is_unbounded(high[i]))]
        if missing:
            listed = ", ".join(f"{i} ({fnames[i]}, bounds {low[i]:g}..{high[i]:g})"
                               for i in missing)
            example = " ".join(f"--range {fnames[i]}=LO,HI" for i in missing)
            plural = "s" if len(missing) > 1 else ""
            raise GymAdapterError(
                f"gym env {env_id}: observation dimension{plural} {listed} "
                f"{'have' if plural else 'has'} no finite bounds; rtmba needs a range for "
                f"every feature. Give {'them' if plural else 'it'}: {example} (or --env-opt "
                f"range.{fnames[missing[0]]}=LO,HI; in Python GymEnv(..., ranges={{"
                f"{fnames[missing[0]]!r}: (lo, hi)}}))"
            )
        nbins: dict[int, int] = {}
        if isinstance(bins, int) and not isinstance(bins, bool):
            nbins = dict.fromkeys(range(dim), bins)
        elif isinstance(bins, Mapping):
            nbins = {dim_of(k, "bins"): v for k, v in bins.items()}
        elif bins is not None:
            raise GymAdapterError(f"gym env {env_id}: bins must be an int or a mapping, "
                                  f"got {bins!r}")
        for i, n in nbins.items():
            if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
                raise GymAdapterError(f"gym env {env_id}: bins for {fnames[i]} must be a whole "
                                      f"number >= 1, got {n!r}")
        integer_dtype = np.issubdtype(space.dtype, np.integer)
        self._low = np.array([user.get(i, (low[i], high[i]))[0] for i in range(dim)])
        self._high = np.array([user.get(i, (low[i], high[i]))[1] for i in range(dim)])
        self._clip_mask = np.array([i in user for i in range(dim)], dtype=bool)
        self._bins = np.array([nbins.get(i, 0) for i in range(dim)], dtype=np.int64)
        self._shape = space.shape
        features = []
        for i in range(dim):
            if self._bins[i]:
                features.append(FeatureSpec(name=fnames[i], min=0.0,
                                            max=float(self._bins[i] - 1), discrete=True))
            else:
                features.append(FeatureSpec(name=fnames[i], min=float(self._low[i]),
                                            max=float(self._high[i]),
                                            discrete=bool(integer_dtype)))
        return features

    # -- the Environment contract --------------------------------------------------------

    @property
    def spec(self) -> EnvSpec:
        return self._spec

    def observation(self, obs: Any) -> np.ndarray:
        """A gymnasium observation as rtmba's state vector."""
        if self._kind == "discrete":
            if self._decode is None:
                return np.array([float(int(obs))])
            return np.asarray(self._decode(int(obs)), dtype=np.float64).ravel()
        x = np.asarray(obs, dtype=np.float64).ravel()
        if self._kind == "multidiscrete":
            return x
        if self.clip and self._clip_mask.any():
            clipped = np.clip(x, self._low, self._high)
            changed = self._clip_mask & (clipped != x)
            if changed.any():
                self.clipped += int(changed.sum())
                x = np.where(self._clip_mask, clipped, x)
        if self._bins.any():
            x = bin_indices(x, self._low, self._high, self._bins)
        return x

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed)
        return self.observation(obs), dict(info)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < self._spec.num_actions:
            raise ValueError(f"action {a} is not in 0..{self._spec.num_actions - 1}")
        obs, reward, terminated, truncated, info = self.env.step(a + self._action_start)
        return self.observation(obs), float(reward), bool(terminated), bool(truncated), dict(info)

    def close(self) -> None:
        self.env.close()


def parse_range(text: str) -> tuple[float, float]:
    """``"LO,HI"`` (or ``LO:HI``) as two floats."""
    sep = "," if "," in text else ":"
    lo, found, hi = text.partition(sep)
    if not found:
        raise ValueError(f"{text!r} is not LO,HI (e.g. -3,3)")
    try:
        return float(lo), float(hi)
    except ValueError:
        raise ValueError(f"{text!r} is not LO,HI (e.g. -3,3)") from None
