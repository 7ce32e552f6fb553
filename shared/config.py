"""Configuration: one TOML file with a section per service, every key checked.

Unknown keys, wrong types and out-of-range values fail at start with a message that
names the key (``actor.rate_hz``) and says what is wrong.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from shared.keys import check_name
from shared.options import close_match, parse_bool  # noqa: F401 - parse_bool re-exported

# The registry (services/agents.py) checks agent names, planner names and their options
# before anything starts; a config only says which.
AGENT_HELP = "an agent of `rtmba agents` (rmax, texplore, qlearning, sarsa, dyna, ...)"


class ConfigError(ValueError):
    """A configuration a person must fix; the message says which key and why."""


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


def _check_endpoint(value: str) -> str:
    proto, _, rest = value.partition("/")
    if proto not in {"tcp", "udp", "tls", "quic", "unixsock-stream", "ws"} or not rest:
        raise ValueError(
            f"endpoint {value!r} must look like tcp/127.0.0.1:7447 (protocol/address:port)"
        )
    if proto in {"tcp", "udp", "tls", "quic", "ws"}:
        host, sep, port = rest.split("#")[0].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"endpoint {value!r} needs a host and a port 0-65535")
    return value


class BusConfig(Section):
    """How a service joins the zenoh bus."""

    mode: Literal["client", "peer"] = "client"
    connect: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = Field(default_factory=list)
    connect_timeout_s: float = Field(default=10.0, gt=0, le=600)
    # TLS and user/password authentication (see docs/deployment.md).
    tls_root_ca: str | None = Field(
        default=None, description="CA certificate (PEM file) that signed the router's")
    tls_cert: str | None = Field(
        default=None, description="this service's certificate (PEM), for mutual TLS")
    tls_key: str | None = Field(default=None, description="its private key (PEM), for mutual TLS")
    user: str | None = Field(default=None, description="user name for zenoh user/password auth")
    password: str | None = Field(
        default=None, description="its password (prefer password_file; never commit one)")
    password_file: str | None = Field(
        default=None, description="file whose first line is the password")

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, values: list[str]) -> list[str]:
        return [_check_endpoint(v) for v in values]

    @model_validator(mode="after")
    def _credentials(self) -> BusConfig:
        _check_credentials(self.user, self.password, self.password_file)
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("tls_cert and tls_key go together (mutual TLS)")
        return self


def _check_credentials(user: str | None, password: str | None,
                       password_file: str | None) -> None:
    if password is not None and password_file is not None:
        raise ValueError("give password or password_file, not both")
    if user is None and (password is not None or password_file is not None):
        raise ValueError("a password needs a user")
    if user is not None and (not user or ":" in user):
        raise ValueError(f"user {user!r} must be non-empty and contain no ':'")


ROLES = ("env", "actor", "learner", "planner", "observer")


class AclGrant(Section):
    """Who may publish what: sessions matching a subject get the keys of their roles."""

    roles: list[Literal["env", "actor", "learner", "planner", "observer"]] = Field(
        min_length=1, description="env, actor, learner, planner, observer (read only)")
    usernames: list[str] = Field(default_factory=list, description="zenoh user/password users")
    cert_common_names: list[str] = Field(
        default_factory=list, description="CN of the peer's TLS/QUIC certificate")

    @model_validator(mode="after")
    def _subject(self) -> AclGrant:
        if not self.usernames and not self.cert_common_names:
            raise ValueError("a grant needs usernames or cert_common_names")
        return self


class RouterConfig(Section):
    """The zenoh router: endpoints, TLS, user/password auth and access control."""

    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(
        default_factory=list, description="other routers to link to (one router per host)")
    tls_cert: str | None = Field(
        default=None, description="router certificate (PEM) for tls/ and quic/ endpoints")
    tls_key: str | None = Field(default=None, description="its private key (PEM)")
    tls_root_ca: str | None = Field(
        default=None, description="CA (PEM) that signed the routers' certificates")
    users_file: str | None = Field(
        default=None, description="user:password lines; sessions must authenticate")
    user: str | None = Field(
        default=None, description="this router's user name towards the routers it connects to")
    password: str | None = Field(default=None, description="(prefer password_file)")
    password_file: str | None = Field(default=None, description="file holding that password")
    acl: list[AclGrant] = Field(
        default_factory=list,
        description="access control: on when non-empty; anything not granted is denied")
    zenoh: dict[str, Any] = Field(
        default_factory=dict,
        description="extra zenoh config, path = value, e.g. 'transport/link/tx/lease' = 10000")

    @field_validator("listen")
    @classmethod
    def _endpoints(cls, values: list[str]) -> list[str]:
        if not values:
            raise ValueError("a router needs at least one listen endpoint")
        return [_check_endpoint(v) for v in values]

    @field_validator("connect")
    @classmethod
    def _connect(cls, values: list[str]) -> list[str]:
        return [_check_endpoint(v) for v in values]

    @model_validator(mode="after")
    def _security(self) -> RouterConfig:
        _check_credentials(self.user, self.password, self.password_file)
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("tls_cert and tls_key go together")
        secure = [e for e in self.listen if e.split("/", 1)[0] in {"tls", "quic"}]
        if secure and self.tls_cert is None:
            raise ValueError(f"{secure[0]} needs tls_cert and tls_key")
        return self


class EnvConfig(Section):
    """The environment service."""

    id: str = Field(default="env0", description="env id: the key chunk env/<id>/")
    name: str = Field(default="taxi", description="built-in name, package.module:factory or gym:ID")
    options: dict[str, str] = Field(default_factory=dict,
                                    description="env options, as --env-opt key=value")
    mode: Literal["lockstep", "free"] = Field(
        default="lockstep", description="step on each answer, or at rate_hz with the newest")
    rate_hz: float = Field(default=10.0, gt=0, le=10_000, description="free-running step rate")
    max_steps: int = Field(default=1000, ge=1, le=10_000_000,
                           description="per-episode step cap, a non-terminal end")
    episodes: int | None = Field(default=None, ge=1, description="stop after this many")
    total_steps: int | None = Field(
        default=None, ge=1, description="stop after this many steps in all (the episode "
        "under way ends there, cut off)")
    seed: int = Field(default=0, description="episode e starts from seed * 1000003 + e")
    lockstep_timeout_s: float = Field(
        default=1.0, gt=0, le=3600, description="re-publish the observation if no action"
    )
    seeds_file: str | None = Field(
        default=None, description="JSON lines of seed transitions the learner trains on first"
    )
    episodes_file: str = Field(
        default="episodes.csv", description="its per-episode CSV, a file name in the run dir "
        "(a fleet's envs write episodes-<actor>.csv each)")

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        return check_name("env id", v)

    @field_validator("episodes_file")
    @classmethod
    def _episodes_file(cls, v: str) -> str:
        if not v.endswith(".csv"):
            raise ValueError(f"episodes_file {v!r} must end in .csv")
        return check_name("episodes_file", v)


class ActorConfig(Section):
    """The control loop."""

    id: str = Field(default="actor0", description="actor id: the key chunk experience/<id>")
    env_id: str = Field(default="env0", description="the env it acts in (also for learner, "
                                                    "planner)")
    rate_hz: float = Field(default=10.0, gt=0, le=2000, description="real-time control rate")
    rollouts: int | None = Field(
        default=None, ge=1, description="budgeted mode: act after this many planning updates"
    )
    budget_timeout_s: float = Field(default=5.0, gt=0, le=3600,
                                    description="budgeted mode: act anyway after this")
    wait_for_policy_s: float = Field(
        default=30.0, ge=0, le=3600,
        description="before the first tick, wait this long for a planner's first policy")
    fallback: Literal["random", "first"] = Field(
        default="random", description="action when no policy covers the state (counted)")
    exploration: Literal["greedy", "epsilon", "boltzmann"] = Field(
        default="greedy", description="how the actor picks from the action values it holds")
    epsilon: float = Field(default=0.1, ge=0.0, le=1.0,
                           description="epsilon-greedy: chance of a uniform action")
    tau: float = Field(default=0.2, gt=0.0, le=1e6, description="Boltzmann temperature")
    log_memory: int = Field(default=10_000, ge=100,
                            description="newest experiences kept in memory (encoded); older "
                            "ones are read back from the log file")
    seed: int = Field(default=0, description="tie-breaks, exploration, fallbacks")
    spin_us: float = Field(default=200.0, ge=0, le=10_000,
                           description="longest final busy-wait before a deadline")
    experience_interval_s: float = Field(
        default=0.04, ge=0.0, le=1.0,
        description="real time: experiences leave at most this often, batched (0: each alone)")
    spin_quantile: float = Field(
        default=0.5, gt=0.0, lt=1.0,
        description="the spin adapts to cover this fraction of measured wake-up latencies")
    cpu: int | None = Field(default=None, ge=0, description="pin the actor to this CPU")
    backup_ticker: bool = Field(
        default=True, description="real time: a second ticker on another CPU takes any tick "
        "the first has not taken backup_after_ms past its deadline (needs 2 CPUs)")
    backup_after_ms: float = Field(
        default=1.0, gt=0.0, le=1000.0,
        description="how late the backup ticker steps in (at most a quarter period)")
    nice: int = Field(default=-5, ge=-20, le=19, description="priority, where allowed")
    realtime_priority: int | None = Field(
        default=50, ge=1, le=99,
        description="SCHED_FIFO priority for the actor's threads where allowed; none = off")

    @field_validator("id", "env_id")
    @classmethod
    def _id(cls, v: str) -> str:
        return check_name("id", v)


class LearnerConfig(Section):
    """Model learning (or the policy itself, for model-free agents)."""

    id: str = Field(default="learner0", description="learner id: the key chunk model/<id>")
    agent: str = Field(default="rmax", min_length=1, description=AGENT_HELP)
    seed: int = Field(default=0, description="bagging and tree randomness")
    shard: int = Field(default=0, ge=0, description="a sharded learner's part: this process "
                       "trains shard `shard` of `shards` of the model's outputs")
    shards: int = Field(default=1, ge=1, le=1024, description="the learner's processes (1: "
                        "one learns the whole model)")
    options: dict[str, Any] = Field(
        default_factory=dict, description="the agent's learner options (see the tables "
        "below, and `rtmba agents`)")

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        return check_name("learner id", v)

    @model_validator(mode="after")
    def _shard(self) -> LearnerConfig:
        if self.shard >= self.shards:
            raise ValueError(f"shard {self.shard} of {self.shards}: the shards are numbered 0 "
                             f"to {self.shards - 1}")
        return self


class PlannerConfig(Section):
    """Planning on the learner's model."""

    id: str = Field(default="planner0", description="planner id: the key chunk policy/<id>")
    algorithm: str = Field(
        default="value_iteration", min_length=1, description="value_iteration or uct; "
        "`rtmba run` uses the agent's own unless the file or --planner chooses another its "
        "model suits")
    gamma: float = Field(default=0.99, gt=0.0, lt=1.0, description="discount")
    tolerance: float = Field(default=1e-4, gt=0.0, le=1.0,
                             description="value iteration stops below this change")
    seed: int = Field(default=0, description="rollout randomness")
    options: dict[str, Any] = Field(
        default_factory=dict, description="the planner's options (see the tables below, "
        "and `rtmba agents`)")

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        return check_name("planner id", v)


class RunConfig(Section):
    """One experiment or deployment."""

    name: str = Field(default="default", description="key prefix rtmba/<name>/")
    dir: str | None = Field(default=None, description="results, logs and checkpoints")
    agent: str = Field(default="rmax", min_length=1, description="the agent of `rtmba run`")
    episodes: int = Field(default=100, ge=1, description="`rtmba run` stops after these")
    seed: int = Field(default=0, description="`rtmba run --seed` sets every service's")
    timeout_s: float | None = Field(default=None, gt=0, description="stop the run after this")
    actors: int = Field(default=1, ge=1, le=64, description="`rtmba run`'s env+actor pairs (a "
                        "fleet), all feeding one learner")
    planners: int = Field(default=1, ge=1, le=16, description="`rtmba run`'s planners: each "
                          "plans from every actor's state with its own seed; actors merge "
                          "their values (root-parallel)")
    learner_shards: int = Field(default=1, ge=1, le=64, description="`rtmba run`'s learner "
                                "processes: each trains some of the model's outputs' forests "
                                "on every experience; planners combine their parts")

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return check_name("run name", v)


class Config(Section):
    run: RunConfig = Field(default_factory=RunConfig)
    bus: BusConfig = Field(default_factory=BusConfig)
    router: RouterConfig = Field(default_factory=RouterConfig)
    env: EnvConfig = Field(default_factory=EnvConfig)
    actor: ActorConfig = Field(default_factory=ActorConfig)
    learner: LearnerConfig = Field(default_factory=LearnerConfig)
    planner: PlannerConfig = Field(default_factory=PlannerConfig)

    @model_validator(mode="after")
    def _one_agent(self) -> Config:
        # run.agent names the agent; the learner runs it unless told otherwise.
        if "agent" not in self.learner.model_fields_set and "agent" in self.run.model_fields_set:
            self.learner.agent = self.run.agent
        return self


def _unknown_key(loc: tuple[Any, ...]) -> str:
    """What to say of a key no section has: the closest valid key, or where such keys go."""
    model: Any = Config  # a section model as the loop walks down; None when not one
    for part in loc[:-1]:
        field = getattr(model, "model_fields", {}).get(str(part))
        model = field.annotation if field is not None else None
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            model = None
            break
    key = str(loc[-1])
    if model is not None:
        near = close_match(key, model.model_fields)
        if near is not None:
            return f"unknown key; did you mean {near!r}?"
    if len(loc) == 2 and loc[0] in ("learner", "planner", "run"):
        return ("unknown key; an agent's options go in [learner.options] or [planner.options] "
                "(rtmba agents lists them)")
    return "unknown key (check the spelling; see docs/configuration.md)"


def explain(error: ValidationError, source: str = "config") -> str:
    """One line per problem, naming the dotted key."""
    lines = []
    for item in error.errors():
        key = ".".join(str(p) for p in item["loc"]) or "(top level)"
        msg = item["msg"]
        if item["type"] == "extra_forbidden":
            msg = _unknown_key(item["loc"])
        elif "input" in item and item["type"] not in {"missing"}:
            shown = repr(item["input"])
            msg = f"{msg} (got {shown[:80]})"
        lines.append(f"{source}: {key}: {msg}")
    return "\n".join(lines)


def build(data: dict[str, Any], source: str = "config") -> Config:
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(explain(exc, source)) from None


def load(path: str | Path | None, overrides: dict[str, Any] | None = None) -> Config:
    """Read a TOML file (or start from defaults) and apply dotted-key overrides."""
    data: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        source = str(path)
        try:
            data = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        node = data
        *parents, leaf = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return build(data, source)


def dump(config: Config) -> str:
    """The fully resolved configuration as TOML (None values omitted)."""
    return tomli_w.dumps(config.model_dump(exclude_none=True))
