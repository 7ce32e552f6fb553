"""The agents: each a named composition of a model learner, a planner and an exploration rule.

This table is the one place an agent is declared. The learner and planner services build
their parts from it, ``rtmba run`` (on the bus or ``--local``), ``rtmba experiment`` and
``rtmba agents`` read it, and every part's options are checked against its options class
here, before any process starts. Adding an agent is its module (a learner or planner class
with ``name``, ``Options`` and the interface of :mod:`services.learner.agents` or
:mod:`services.planner.interface`) and one line in :data:`AGENTS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Any

from shared.config import Config, LearnerConfig, PlannerConfig
from shared.description import EnvSpec
from shared.options import OptionError, as_table, close_match, parse

if TYPE_CHECKING:
    from services.planner.forest_planner import PlannerChoice

# Parts are named by "module:attribute" and imported on first use, so that a process loads
# only the parts it runs (a learner's own model, a planner's own core: numba, scipy and
# the other agents' modules stay out of the actor, the env and the other parts' processes).
LEARNERS: dict[str, str] = {
    "rmax": "services.learner.rmax:RMaxAgent",
    "texplore": "services.learner.texplore_agent:TexploreAgent",
    "qlearning": "services.learner.qlearning:QLearningAgent",
    "sarsa": "services.learner.sarsa:SarsaLambdaAgent",
    "dyna": "services.learner.dyna:DynaAgent",
    "factored-rmax": "services.learner.factored_rmax:FactoredRMaxAgent",
    "met-rmax": "services.learner.met_rmax:MetRMaxAgent",
    "doormax": "services.learner.doormax:DoormaxAgent",
    "beb": "services.learner.beb:BEBAgent",
    "boss": "services.learner.boss:BOSSAgent",
    "bayes-dp": "services.learner.bayes_dp:BayesDPAgent",
    "gp": "services.learner.gp_learner:GPModelLearner",
}
# Every planner any agent uses, by name.
PLANNERS: dict[str, str] = {
    "value_iteration": "services.planner.vi_core:ValueIterationCore",
    "uct": "services.planner.uct_core:UCTCore",
    "gridvi": "services.planner.gridvi_core:GridVICore",
}


@cache
def load_part(path: str) -> Any:
    """The attribute ``path`` ("module:attribute") names, its module imported now."""
    module, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class Agent:
    """``learner`` and ``planner`` name part classes (``planner`` None: the learner
    publishes the policy itself) by their keys in :data:`LEARNERS` and :data:`PLANNERS`;
    the properties ``learner`` and ``planner`` are the classes, imported on first use.
    ``exploration`` is how the actor picks from the action values it holds;
    ``learner_options`` / ``planner_options`` are this agent's presets, which a config may
    override. ``planner_by_env`` ("module:function") picks another planner from the env's
    description (and the learner's options) when the user names no planner and sets no
    planner option; None keeps ``planner``."""

    name: str
    summary: str
    learner_name: str  # a learner class: name, Options, model_kind, the learner interface
    planner_name: str | None  # a planner class: name, Options, accepts, the core interface
    exploration: str = "greedy"
    learner_options: Mapping[str, Any] = field(default_factory=dict)
    planner_options: Mapping[str, Any] = field(default_factory=dict)
    planner_by_env_path: str | None = None

    @property
    def learner(self) -> type[Any]:
        return load_part(LEARNERS[self.learner_name])

    @property
    def planner(self) -> type[Any] | None:
        if self.planner_name is None:
            return None
        return load_part(PLANNERS[self.planner_name])

    @property
    def planner_by_env(self) -> Callable[[EnvSpec, Any], PlannerChoice | None] | None:
        if self.planner_by_env_path is None:
            return None
        return load_part(self.planner_by_env_path)


AGENTS: dict[str, Agent] = {a.name: a for a in (
    Agent("rmax", "R-Max: counts per state-action, unknown pairs worth Vmax; value iteration",
          "rmax", "value_iteration"),
    Agent("texplore", "TEXPLORE: random forests of C4.5/M5 trees predicting relative effects; "
          "UCT(lambda) on the forest (with no planner option, chosen from the env's description: "
          "value iteration with explicit exploration where its discrete states can be listed "
          "in full, VANIR on a joint model or a binned view where they suit)", "texplore", "uct",
          planner_by_env_path="services.planner.forest_planner:forest_planner"),
    Agent("qlearning", "Q-learning, tabular or tile-coded; epsilon-greedy 0.1; no planner",
          "qlearning", None, "epsilon"),
    Agent("sarsa", "SARSA(lambda) with tile coding and replacing traces; epsilon-greedy 0.1",
          "sarsa", None, "epsilon"),
    Agent("dyna", "Dyna-Q: tabular Q plus simulated updates from a learned model",
          "dyna", None, "epsilon"),
    Agent("factored-rmax", "factored R-Max: counts per feature on the env's declared DBN, "
          "unknown pairs worth Vmax; value iteration", "factored-rmax", "value_iteration"),
    Agent("met-rmax", "Met-R-Max: factored R-Max learning each factor's parents (at most k) "
          "with the adaptive k-meteorologists; value iteration", "met-rmax",
          "value_iteration"),
    Agent("doormax", "DOORMAX: effects under conjunctions of the env's relations, unknown "
          "pairs worth Vmax; value iteration", "doormax", "value_iteration"),
    Agent("beb", "BEB: sparse Dirichlet posterior mean plus a beta / (1 + n) reward bonus; "
          "value iteration", "beb", "value_iteration"),
    Agent("boss", "BOSS: K models sampled from sparse Dirichlet posteriors, merged "
          "optimistically, drawn again when a pair reaches B visits; value iteration",
          "boss", "value_iteration"),
    Agent("bayes-dp", "Bayesian DP: one model sampled from sparse Dirichlet posteriors per "
          "episode, acted on greedily; value iteration", "bayes-dp", "value_iteration"),
    Agent("gp-rmax", "GP-RMAX: a Gaussian process per feature and action (ARD), optimistic "
          "where uncertain; value iteration on a grid", "gp", "gridvi"),
)}


def _named(table: dict[str, Any], name: str, what: str, prefix: str = "") -> Any:
    """``table[name]``; OptionError naming the closest entry otherwise."""
    if name in table:
        return table[name]
    near = close_match(name, table)
    said = f"; did you mean {near!r}?" if near else ""
    raise OptionError(f"{prefix}unknown {what} {name!r}{said} ({what}s: {', '.join(table)})")


def agent(name: str) -> Agent:
    """The agent called ``name`` (see ``rtmba agents``)."""
    return _named(AGENTS, name, "agent")


def planner_class(name: str) -> type[Any]:
    return load_part(_named(PLANNERS, name, "planner", "planner.algorithm: "))


class _BelongsElsewhere(Mapping[str, str]):
    """Hints for keys that are options of another part, worked out (importing every part)
    only when a key is not one of ``part``'s own."""

    def __init__(self, part: type[Any], section: str) -> None:
        self._part, self._section = part, section
        self._hints: dict[str, str] | None = None

    def _table(self) -> dict[str, str]:
        if self._hints is None:
            self._hints = _belongs_elsewhere(self._part, self._section)
        return self._hints

    def __getitem__(self, key: str) -> str:
        return self._table()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


def _belongs_elsewhere(part: type[Any], section: str) -> dict[str, str]:
    """Hints for keys that are options of another part: where they go instead."""
    hints: dict[str, str] = {}
    others = [(load_part(c), "learner", "learner.options", "--learner-opt")
              for c in LEARNERS.values()]
    others += [(load_part(c), "planner", "planner.options", "--planner-opt")
               for c in PLANNERS.values()]
    for other, role, other_section, flag in others:
        if other is part:
            continue
        if other_section != section:
            where = f"{other_section}, {flag}"
        elif role == "planner":
            where = f"--planner {other.name}"
        else:
            where = "--agent " + " or ".join(a.name for a in AGENTS.values()
                                             if a.learner is other)
        for key in other.Options.__dataclass_fields__:
            if key not in part.Options.__dataclass_fields__:
                hints.setdefault(key, f"it is an option of the {other.name} {role} ({where})")
    return hints


def learner_options(spec_agent: Agent, raw: Mapping[str, Any]) -> Any:
    """The learner's options: the agent's presets, then ``raw`` (learner.options)."""
    part = spec_agent.learner
    return parse(part.Options, {**spec_agent.learner_options, **raw}, "learner.options",
                 part.name, _BelongsElsewhere(part, "learner.options"))


def planner_options(planner: type[Any], spec_agent: Agent | None, raw: Mapping[str, Any]) -> Any:
    presets = dict(spec_agent.planner_options) if spec_agent and \
        spec_agent.planner_name == planner.name else {}
    return parse(planner.Options, {**presets, **raw}, "planner.options", planner.name,
                 _BelongsElsewhere(planner, "planner.options"))


def make_learner(spec: EnvSpec, cfg: LearnerConfig) -> Any:
    """The learner ``cfg.agent`` names, built with its checked options."""
    entry = agent(cfg.agent)
    options = learner_options(entry, cfg.options)
    build = getattr(entry.learner, "from_options", entry.learner)
    try:
        learner = build(spec, options, seed=cfg.seed)
    except ValueError as exc:
        if str(exc).startswith("learner.options"):
            raise
        raise ValueError(f"learner.options for {cfg.agent}: {exc}") from None
    if cfg.shards > 1:
        shard = getattr(learner, "shard", None)  # a learner whose model splits by output
        if shard is None:
            raise ValueError(f"{cfg.agent}'s learner cannot be sharded (only texplore's "
                             "forests split by output): use one learner shard")
        shard(cfg.shard, cfg.shards)
    return learner


def make_planner(spec: EnvSpec, cfg: PlannerConfig, budget_rollouts: int | None = None,
                 agent_name: str | None = None) -> Any:
    """The planner ``cfg.algorithm`` names, built with its checked options."""
    part = planner_class(cfg.algorithm)
    entry = AGENTS.get(agent_name) if agent_name else None
    options = planner_options(part, entry, cfg.options)
    return part(spec, cfg, options, budget_rollouts)


def planner_for(entry: Agent, chosen: str | None) -> str | None:
    """The planner an agent runs: its own, or ``chosen`` where its learner's model suits
    that planner; None for an agent without one."""
    if entry.planner_name is None:
        if chosen is not None:
            raise OptionError(f"--planner {chosen}: {entry.name} runs no planner (its learner "
                              "publishes the policy)")
        return None
    if chosen is None:
        return entry.planner_name
    part = planner_class(chosen)
    kind = getattr(entry.learner, "model_kind", None)
    if kind not in part.accepts:
        raise OptionError(f"planner {chosen} cannot plan on {entry.name}'s {kind} model "
                          f"(it plans on: {', '.join(part.accepts)})")
    return chosen


@dataclass(frozen=True)
class ResolvedAgent:
    """An agent with every option checked and its defaults filled in."""

    agent: Agent
    planner: str | None
    learner_options: Any
    planner_options: Any | None
    # Why the planner is not the agent's own, when the env's description chose it.
    planner_why: str = ""
    # Env options the description's choice needs (the user's own win).
    env_presets: Mapping[str, str] = field(default_factory=dict)

    def tables(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """learner.options and planner.options as written to a run's config.toml."""
        return (as_table(self.learner_options),
                as_table(self.planner_options) if self.planner_options is not None else {})


def resolve(config: Config, spec: EnvSpec, planner_chosen: str | None = None,
            described: EnvSpec | None = None) -> ResolvedAgent:
    """``config``'s agent checked against the env ``spec`` before anything starts: its
    options, its planner's, and what the two must agree on. OptionError (or ValueError from
    a part that refuses the env) says what to change. ``described`` is the env's own
    description where the user's options show it otherwise (bins of a continuous state):
    the defaults are chosen from it."""
    entry = agent(config.learner.agent)
    planner = planner_for(entry, planner_chosen)
    lopts = learner_options(entry, config.learner.options)
    check_env = getattr(entry.learner, "check_env", None)  # a learner that may refuse the env
    if check_env is not None:
        check_env(spec, lopts)
    choice = by_env(entry, described or spec, lopts, planner_chosen, config.planner.options)
    presets: Mapping[str, Any] = {}
    if choice is not None:
        planner, presets = choice.planner, choice.presets
        if choice.learner_presets:  # the user's learner options still win
            lopts = learner_options(entry, {**choice.learner_presets,
                                            **config.learner.options})
    popts = None
    if planner is not None:
        part = planner_class(planner)
        popts = planner_options(part, entry, {**presets, **config.planner.options})
        _check_pair(entry, part, lopts, popts, spec)
    return ResolvedAgent(entry, planner, lopts, popts, choice.why if choice else "",
                         choice.env_presets if choice else {})


def by_env(entry: Agent, spec: EnvSpec, lopts: Any, planner_chosen: str | None,
           planner_raw: Mapping[str, Any]) -> PlannerChoice | None:
    """The planner the env's description chooses for ``entry``, or None: only when the
    user named no planner and set no planner option (an option belongs to the planner the
    user has in mind, the agent's own)."""
    if entry.planner_by_env is None or planner_chosen is not None or planner_raw:
        return None
    return entry.planner_by_env(spec, lopts)


def _check_pair(entry: Agent, planner: type[Any], lopts: Any, popts: Any, spec: EnvSpec) -> None:
    lh, ph = getattr(lopts, "history", 0), getattr(popts, "history", None)
    if ph is not None and lh != ph:
        raise OptionError(f"learner.options.history ({lh}) and planner.options.history ({ph}) "
                          "must be equal: the model's input and the planner's state both hold "
                          "the last k actions")
    kind = getattr(entry.learner, "model_kind", None)
    if planner.name == "value_iteration":
        if kind == "forest":
            check_tabulable = load_part("services.planner.forest_table:check_tabulable")
            check_tabulable(spec, lh)
        elif popts.explores:
            raise OptionError("planner.options exploration, ee_* and exact_k are for a "
                              "TEXPLORE forest; an R-Max model explores through its unknown "
                              "pairs")
