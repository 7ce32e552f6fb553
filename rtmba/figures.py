"""Published figures ``rtmba reproduce`` runs: per figure its experiment matrix and the
claims its source makes, each with a check over the results (:mod:`rtmba.claims`).

A new figure is one :class:`Figure` entry in :data:`FIGURES`.
"""

from __future__ import annotations

from dataclasses import dataclass

from rtmba.claims import (
    Claim,
    Domain,
    ahead,
    ahead_of_each,
    ahead_of_worst,
    learns_first,
    mean_below,
    none_ahead,
    not_behind_best,
)


@dataclass(frozen=True)
class Figure:
    name: str
    title: str
    source: str  # the publication the claims come from
    claims: tuple[Claim, ...]
    # Variants as `rtmba experiment --agents` takes them (NAME:KEY=VALUE:...).
    agents: tuple[str, ...]
    domains: tuple[Domain, ...]  # the envs, each with the quantity drawn for it
    seeds: int  # default seeds 1..seeds
    episodes: int  # default episodes per run
    max_steps: int  # per-episode step cap
    # Budgeted planning updates per action (runs are --local), as `rtmba experiment
    # --rollouts` takes them: a count, or a default with per-agent counts ("1,texplore=100").
    rollouts: str = "1"
    notes: str = ""  # where the matrix departs from the publication's, and why
    # `rtmba experiment --env-opt` values, [ENV:]KEY=VALUE: the publication's task variants.
    env_options: tuple[str, ...] = ()
    # `rtmba experiment --env-run-arg` values, ENV:ARG: an `rtmba run` argument for one env's
    # runs (e.g. a learner option only that env's features allow).
    env_run_args: tuple[str, ...] = ()

    @property
    def envs(self) -> tuple[str, ...]:
        return tuple(d.env for d in self.domains)

    def domain(self, env: str) -> Domain:
        return next(d for d in self.domains if d.env == env)


# GP-RMAX with the publication's exploration whatever the env (the default chooses none on
# avoidance tasks: services/learner/gp_learner.py, is_avoidance_task).
EXPLORING = "gp-rmax:exploration=gp"


def _gp_rmax() -> Figure:
    mountaincar = Domain("mountaincar", "steps", "lower", "steps to the goal")
    pendulum = Domain("pendulum", "steps", "higher", "steps balanced")
    acrobot = Domain("acrobot", "steps", "lower", "steps to the goal")
    bicycle = Domain("bicycle", "steps", "higher", "steps balanced")
    domains = (mountaincar, pendulum, acrobot, bicycle)
    return Figure(
        name="gp-rmax",
        title="GP-RMAX against SARSA(lambda) on two 2-D and two 4-D continuous domains",
        source="Jung & Stone 2010, Gaussian Processes for Sample Efficient Reinforcement "
               "Learning with RMAX-like Exploration (GP-RMAX)",
        claims=(
            Claim("GP-RMAX with exploration on Mountain Car averages under 300 steps per "
                  "episode over episodes 11-20",
                  mean_below(EXPLORING, mountaincar, 11, 20, 300)),
            Claim("GP-RMAX with exploration is ahead of SARSA(lambda) with tile coding on "
                  "every domain by episode 20",
                  ahead(EXPLORING, "sarsa", domains, 11, 20)),
            Claim("exploration helps: GP-RMAX with exploration beats GP-RMAX without it on "
                  "Mountain Car",
                  ahead(EXPLORING, "gp-rmax:exploration=none", (mountaincar,), 11, 20)),
            Claim("(rtmba) GP-RMAX with its defaults (exploration chosen from the env's "
                  "declared reward) is ahead of SARSA(lambda) on every domain by episode 20",
                  ahead("gp-rmax", "sarsa", domains, 11, 20)),
            Claim("(rtmba) GP-RMAX with its defaults is ahead of TEXPLORE on every domain by "
                  "episode 20",
                  ahead("gp-rmax", "texplore", domains, 11, 20)),
        ),
        # The defaults, then the publication's three GP-RMAX variants and its baseline, and
        # TEXPLORE (rtmba's default agent, its defaults: 100 UCT rollouts an action).
        agents=("gp-rmax", EXPLORING, "gp-rmax:exploration=none", "gp-rmax:exploration=grid",
                "sarsa", "texplore"),
        domains=domains,
        seeds=5,
        episodes=20,
        max_steps=1000,
        # The standard tasks: noiseless, Mountain Car from rest in the valley.
        env_options=("deterministic=true", "mountaincar:start=valley"),
        rollouts="1,texplore=100",
        notes="Episodes are capped at 1000 steps on every domain; the publication ran the "
              "pendulum's and the bicycle's episodes for up to 3000. The shorter horizon keeps "
              "the default run within about an hour here; on those two, 1000 steps is "
              "balanced for the whole (shorter) episode.",
    )


# TEXPLORE's exploration variants the thesis compares on car velocity control.
CAR_EPSILON = "texplore:exploration=epsilon:epsilon=0.1"
CAR_BOLTZMANN = "texplore:exploration=boltzmann:temperature=0.2"
CAR_SAMPLED = "texplore:exploration=sampled"


def _car_exploration() -> Figure:
    carvel = Domain("carvel", "reward", "higher", "reward per episode")
    episodes = 8
    return Figure(
        name="car-exploration",
        title="Exploration on TEXPLORE's model: car velocity control between random velocities",
        source="Hester 2012, TEXPLORE: Temporal Difference Reinforcement Learning for Robots "
               "and Time-Constrained Domains (PhD thesis), exploration comparisons on the "
               "simulated car",
        claims=(
            Claim("adding epsilon-greedy, Boltzmann or Bayesian-DP-like exploration does not "
                  f"improve on greedy TEXPLORE (episodes 1-{episodes})",
                  none_ahead((CAR_EPSILON, CAR_BOLTZMANN, CAR_SAMPLED), "texplore", (carvel,),
                             1, episodes)),
        ),
        # Greedy (the default), epsilon 0.1, Boltzmann 0.2, the variance bonus alone at
        # v = 1 and v = 10, one tree per output per episode (Bayesian-DP-like) and each
        # step's best tree (BOSS-like).
        agents=("texplore", CAR_EPSILON, CAR_BOLTZMANN,
                "texplore:exploration=vanir:variance=1:novelty=0",
                "texplore:exploration=vanir:variance=10:novelty=0", CAR_SAMPLED,
                "texplore:exploration=optimistic"),
        domains=(carvel,),
        seeds=5,
        episodes=episodes,
        max_steps=100,  # 10 s at 10 Hz, the thesis's episodes
        rollouts="100",
        notes=f"{episodes} episodes per run where the thesis ran 1,000, so the claim is "
              "checked on the first episodes, where exploration matters most; 5 seeds. That "
              "keeps the default run near an hour on 2 cores (measured: an episode takes about "
              "5 s, the optimistic (BOSS-like) variant's about 55 s, each simulated step "
              "querying every tree where the others read a cached prediction). Budgeted, 100 UCT "
              "rollouts per action, where the thesis planned in real time at 10 Hz. The "
              "brake follows its target within a step (the env's default, no lag) where the "
              "thesis's brake was driven by a PID controller. The variance bonus runs as "
              "VANIR with novelty 0 (the trees' disagreement averaged over the outputs).",
    )



# The tabular models see the car through bins (rtmba experiment's variant env options):
# 10 per continuous feature, zero-aligned as the reference discretises (each value to the
# nearest multiple of range / 10), so the pedal targets keep their tenths and the velocity
# falls in 1.2 m/s bins.
CAR_BINS = ":env.bins=10:env.bin_align=zero"
# PILCO's model, a Gaussian process planned on without optimism, here on GP-RMAX's grid
# (5^4 nodes: the default 11^4 takes about 4 minutes an episode on the car).
CAR_GP = "gp-rmax:exploration=none:grid_nodes=625"
CAR_MODELS = (f"boss{CAR_BINS}", f"bayes-dp{CAR_BINS}", CAR_GP, f"rmax{CAR_BINS}",
              "qlearning")


def _car_models() -> Figure:
    carvel = Domain("carvel", "reward", "higher", "reward per episode")
    episodes = 40
    return Figure(
        name="car-models",
        title="TEXPLORE against other models on car velocity control between random "
              "velocities",
        source="Hester 2012, TEXPLORE: Temporal Difference Reinforcement Learning for Robots "
               "and Time-Constrained Domains (PhD thesis), the model comparison on the "
               "simulated car",
        claims=(
            Claim("TEXPLORE accrues significantly more reward than BOSS, Bayesian DP, a "
                  "Gaussian-process model (PILCO's), R-Max and Q-learning after episode 24 "
                  f"(episodes 25-{episodes}, p < 0.01)",
                  ahead_of_each("texplore", CAR_MODELS, (carvel,), 25, episodes,
                                alpha=0.01)),
        ),
        agents=("texplore", *CAR_MODELS),
        domains=(carvel,),
        seeds=5,
        episodes=episodes,
        max_steps=100,  # 10 s at 10 Hz, the thesis's episodes
        rollouts="1,texplore=100",
        notes=f"{episodes} episodes per run and 5 seeds: the default run took 25 minutes "
              "on 2 cores with one job at load 5-7 (per run TEXPLORE 110-240 s, the GP model "
              "77-99 s, the others 5-19 s), so `--seeds 10` fits in an hour; the claim's "
              "window is episodes "
              f"25-{episodes}. Budgeted: TEXPLORE 100 UCT rollouts per action, the others "
              "one solve (value iteration) or update per step, where the thesis planned in "
              "real time at 10 Hz. BOSS, Bayesian DP and R-Max are tabular: they see each "
              "continuous feature in 10 zero-aligned bins (the reference's discretisation "
              "scheme; the pedal targets exact, the velocity in 1.2 m/s bins), the target "
              "velocity exact; BOSS and Bayesian DP with sparse Dirichlet priors. PILCO is "
              "approximated by its model, a Gaussian process per output, planned on without "
              "optimism by value iteration on a 5^4 grid (GP-RMAX with exploration none); "
              "PILCO's policy search on a parametric policy is not implemented. Q-learning "
              "tile-codes the continuous features (10 tilings of 10 tiles), epsilon-greedy "
              "0.1.",
    )


# TEXPLORE's single exploration rules LEO chooses among (its default arms), and LEO.
# Each sets a planner option, so TEXPLORE keeps UCT where, with none, it would choose value
# iteration (Taxi's 500 states; services/planner/forest_planner.py).
LEO_ARMS = ("texplore:exploration=greedy", "texplore:exploration=ee",
            "texplore:exploration=vanir")
LEO = "texplore:exploration=leo"


def _leo() -> Figure:
    taxi = Domain("taxi", "reward", "higher", "reward per episode")
    lightworld = Domain("lightworld", "reward", "higher", "reward per episode")
    carvel = Domain("carvel", "reward", "higher", "reward per episode")
    domains = (taxi, lightworld, carvel)
    episodes = 20
    late = episodes // 2 + 1  # the second half: the bandit's three first pulls long done
    return Figure(
        name="leo",
        title="LEO: TEXPLORE's exploration rule chosen online by a bandit, against greedy, "
              "EE and VANIR on a haystack (Taxi), an informative domain (Light World) and "
              "the car",
        source="Hester, Lopes & Stone 2013, Learning Exploration Strategies in Model-Based "
               "Reinforcement Learning (AAMAS); Hester 2012, TEXPLORE (PhD thesis)",
        claims=(
            Claim("LEO does about as well as the best single exploration rule on each domain: "
                  f"the best of greedy, EE and VANIR there is not ahead of it (episodes "
                  f"1-{episodes})",
                  not_behind_best(LEO, LEO_ARMS, domains, 1, episodes)),
            Claim("LEO does better than the worst single exploration rule on each domain "
                  f"(episodes 1-{episodes})",
                  ahead_of_worst(LEO, LEO_ARMS, domains, 1, episodes)),
            Claim("(rtmba) once each arm has had its episode, LEO keeps up with the best "
                  f"single rule on each domain: the best is not ahead of it over episodes "
                  f"{late}-{episodes}",
                  not_behind_best(LEO, LEO_ARMS, domains, late, episodes)),
        ),
        agents=(*LEO_ARMS, LEO),
        domains=domains,
        seeds=5,
        episodes=episodes,
        max_steps=100,  # the car's 10 s at 10 Hz; Light World never ends by itself
        rollouts="100",
        # Taxi noiseless (its haystack: the pickup and putdown no feature predicts);
        # Light World with joint effects, the model on which VANIR leaves the first room
        # (docs/results/2026-12-16-joint-effects.md); the car's features are continuous,
        # which joint effects do not take.
        env_options=("taxi:deterministic=true",),
        # Taxi's model without its declared relations (the learner's default there since),
        # as the runs were measured.
        env_run_args=("lightworld:--learner-opt=joint=true", "taxi:--learner-opt=relations=false"),
        notes=f"{episodes} episodes of at most 100 steps on each domain, 5 seeds, 100 UCT "
              "rollouts per action: the default run took 69 minutes on 2 cores at load 5-7 "
              "(other work beside it); the "
              "papers ran hundreds of episodes in real time. LEO's bandit is UCB1 on episode "
              "returns rescaled by the lowest and highest seen (docs/algorithms.md), over "
              "its default arms greedy, EE and VANIR (v 1, n 3), one arm per episode. EE "
              "and VANIR run with their defaults (EE: ee_visits 1, the no-op gate 0.5, the "
              "env's reward max as the optimistic reward). Taxi is the deterministic one "
              "(stochastic Taxi's 6,000-step lifetime is 6 episodes, too few for a bandit "
              "choosing per episode).",
    )


# Fuel World's methods: TEXPLORE's exploration rules on its model, and the flat Bayesian
# models with sparse Dirichlet priors.
FUEL_VARIANTS = (CAR_EPSILON, CAR_BOLTZMANN, "texplore:exploration=vanir:variance=10:novelty=0",
                 CAR_SAMPLED, "texplore:exploration=optimistic")
FUEL_OTHERS = (*FUEL_VARIANTS, "boss", "bayes-dp")
# Learned: 10 episodes in a row averaging -200 or better (most of them reach the goal;
# running out of fuel costs -400).
FUEL_LEARNED, FUEL_WINDOW = -200.0, 10


def _fuelworld() -> Figure:
    fuel = Domain("fuelworld", "reward", "higher", "reward per episode")
    episodes = 40
    return Figure(
        name="fuelworld",
        title="Fuel World: TEXPLORE against exploration rules on its model and Bayesian "
              "models",
        source="Hester 2012, TEXPLORE: Temporal Difference Reinforcement Learning for Robots "
               "and Time-Constrained Domains (PhD thesis), the Fuel World comparison",
        claims=(
            Claim("TEXPLORE accrues the most cumulative reward of all the methods: more than "
                  "each of epsilon-greedy, Boltzmann, the variance bonus, the Bayesian-DP-like "
                  f"and BOSS-like rules, BOSS and Bayesian DP (episodes 1-{episodes})",
                  ahead_of_each("texplore", FUEL_OTHERS, (fuel,), 1, episodes)),
            Claim("TEXPLORE learns fastest: fewer episodes than each other method before "
                  f"{FUEL_WINDOW} episodes in a row average {FUEL_LEARNED:g} or better",
                  learns_first("texplore", FUEL_OTHERS, fuel, FUEL_LEARNED, FUEL_WINDOW,
                               episodes)),
        ),
        agents=("texplore", *FUEL_OTHERS),
        domains=(fuel,),
        seeds=5,
        episodes=episodes,
        max_steps=1000,  # the reference's cap; an episode ends at the goal or without fuel
        # The BOSS-like rule predicts with every tree at every rollout step, about 10 times
        # the work of the others' cached predictions: 5 rollouts keep its runs as long.
        rollouts="1,texplore=50,texplore:exploration=optimistic=5",
        notes=f"{episodes} episodes per run and 5 seeds where the thesis ran 300 episodes "
              "(`--episodes 300 --seeds 30` for its scale). Run time: 77 minutes of one core "
              "at load 4-6 (TEXPLORE 58-264 s a run at 50 UCT rollouts per action, its "
              "exploration rules 20-408 s, BOSS's and Bayesian DP's 1-11 s), so about 40 "
              "minutes with `--jobs 2` on 2 cores. TEXPLORE learns at about episode 29 (the "
              "first 10-episode window averaging -200 or better: 25-31 on seeds 1-5), so the "
              "window holds its learning and the episodes just after; over 300 episodes the "
              "thesis also shows what the methods settle to. Budgeted: 50 rollouts per "
              "action for TEXPLORE and its exploration rules, 5 for the BOSS-like "
              "(optimistic) rule, whose rollout steps cost about 10 times as much; BOSS and "
              "Bayesian DP solve by value iteration once per step. The thesis planned in "
              "real time. The variance bonus runs as VANIR with novelty 0. Learned: the "
              f"first episode from which {FUEL_WINDOW} episodes average {FUEL_LEARNED:g} or "
              f"better ({episodes + 1} where none does).",
    )


FIGURES: dict[str, Figure] = {f.name: f for f in (
    _gp_rmax(), _car_exploration(), _leo(), _car_models(),
    _fuelworld())}
