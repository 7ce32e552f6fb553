"""UCT over a sampled TEXPLORE forest model (RTMBA's planning thread, in process).

Rollouts start at the agent's real state; each step picks the UCB1 action
Q(s,a) + B * 2 * sqrt(ln N(s) / N(s,a)), B = max(rrange, 1) / (1 - gamma), samples
termination then the next state from the model, and backs up
Q(s,a) += alpha (target - Q(s,a)), alpha = 10 / (N(s,a) + 10), passing
lambda * target + (1 - lambda) * max_a Q(s, a) to the step above. A terminal outcome's
target is its reward alone; the depth limit bootstraps from max_a Q; a state repeated on one
path is updated once (at its first visit).

States live in an integer-indexed table (a key per discretised state: discrete features
rounded, continuous ones in ``nstates`` bins, history actions appended). Per (state,
action) the model's prediction is cached as per-feature CDFs plus expected reward,
termination probability and intrinsic bonus (VANIR: ``variance`` x disagreement +
``novelty`` x distance to the nearest real (state, action); explicit exploration, EE: a
(state, action) experienced fewer than ``ee_visits`` times in that exact (discretised)
state plans with reward max(predicted, ``ee_reward``), see :class:`Exploration`); the
cache is refreshed lazily after a model change, when every state's counts are also capped
(N(s,a) <= 10, N(s) <= 10 x actions) so new information can move the values. The rollout
loop is jitted.

Exploration ``model`` "sampled" plans each episode on one tree per output, drawn at its
start; "optimistic" takes at each rollout step the tree (tree k of every output as model k)
whose outcome is worth the most (see :mod:`services.planner.tree_models`). LEO switches
the rule between episodes (:meth:`UCTPlanner.set_exploration`, :mod:`services.planner.leo`).

The table is bounded (``max_states``, by default what fits in ``TABLE_BUDGET_MB``): when it
is full, the half of the states least recently reached by a rollout is dropped. Rollouts
through a model's imagined states (a forest predicts each feature on its own, so on many
features it invents combinations no real path has) would otherwise grow it without end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from services.planner.tree_models import (
    MODELS,
    draw_index,
    draw_trees,
    one_tree_per_output,
    tree_distribution,
    tree_mean,
    tree_view,
)
from shared.choice import explore
from shared.description import EnvSpec
from shared.forest.format import ForestArrays, ForestSnapshot
from shared.forest.inference import (
    NO_DATA_REWARD,
    novelty_distance,
    output_distribution,
    output_mean,
    seed_sampler,
    visit_stats,
)
from shared.kernels import kernel
from shared.relation_kernel import RelationArrays, relation_bits, relations_for

COUNT_CAP = 10
TABLE_BUDGET_MB = 128.0  # the default bound on the state table's memory
OUT_OF_BOUNDS_EPS = 1e-6
_CHUNK = 32  # rollouts per jitted call when planning against a deadline
VANIR_SCALES = ("mean", "sum")


@dataclass(frozen=True)
class Exploration:
    """How the agent explores: ``epsilon`` for epsilon-greedy real actions (see
    :func:`choose_action`), ``variance`` (v) and ``novelty`` (n) weights of VANIR's intrinsic
    rewards added to the model's reward in rollouts. All zero: greedy on the averaged model."""

    epsilon: float = 0.0
    variance: float = 0.0
    novelty: float = 0.0
    # Explicit exploration (TEXPLORE-EE, R-Max-like optimism for rarely tried pairs):
    # a (state, action) taken fewer than ``ee_visits`` times in that exact (discretised)
    # real state, and whose trees' disagreement summed over outputs is at least
    # ``ee_uncertain``, plans with reward max(predicted, ``ee_reward``) (None: the env's
    # reward max, R-Max's value); with ``ee_terminal`` such a pair ends the rollout worth
    # ee_reward / (1 - gamma), as R-Max's unknown pairs do. ee_visits 0: off.
    ee_visits: int = 0
    ee_reward: float | None = None
    ee_uncertain: float = 0.0
    ee_terminal: bool = False
    # ... and only if the model predicts the pair leaves the state unchanged with at least
    # this probability (a "no-op" by the model's default generalization: in haystack
    # domains the unusual outcomes hide among actions believed to do nothing, while an
    # action whose effect is modelled reveals its outcome elsewhere by generalization).
    ee_noop: float = 0.0
    # ... and only in a state the agent has been in for real (any action). The forest
    # predicts each feature on its own, so rollouts pass through states it invents (Light
    # World's sensors lit in combinations no room has); every such state is "untried", and
    # without this gate its optimism pays the planner to dream instead of act.
    ee_known: bool = False
    # The same for VANIR's variance and novelty bonuses.
    vanir_known: bool = False
    # How VANIR's two measures add up over a state's features. "mean" (the reference's,
    # the scale its v = 1, n = 3 were chosen on): the trees' disagreement averaged over the
    # outputs (features, reward, termination) and the novelty distance averaged over the
    # features, so both lie in [0, 1] whatever the number of features. "sum": summed, so on
    # Light World's 17 features the novelty alone can be worth 51 a step against the task's
    # +10 and drowns it.
    vanir_scale: str = "mean"
    # What rollouts plan on (see services/planner/tree_models.py): "average", the forest's
    # averaged prediction; "sampled" (Bayesian-DP-like), per output one tree drawn at each
    # episode's start; "optimistic" (BOSS-like), at each step the tree whose outcome is
    # worth the most.
    model: str = "average"

    def __post_init__(self) -> None:
        if self.vanir_scale not in VANIR_SCALES:
            raise ValueError(f"vanir_scale must be one of {', '.join(VANIR_SCALES)}, "
                             f"got {self.vanir_scale!r}")
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")


def resolve_nstates(nstates: Any, dim: int) -> list[int]:
    """``nstates`` as one bin count per feature (a number applies to every feature; only
    continuous features use it); ValueError when a list has the wrong length or a count < 1."""
    if isinstance(nstates, int | np.integer) and not isinstance(nstates, bool):
        bins = [int(nstates)] * dim
    else:
        bins = [int(b) for b in nstates]
        if len(bins) != dim:
            raise ValueError(f"nstates: {len(bins)} bin counts for {dim} features")
    if any(b < 1 for b in bins):
        raise ValueError(f"nstates must be >= 1, got {bins}")
    return bins


def choose_action(q: np.ndarray, rng: np.random.Generator, epsilon: float = 0.0) -> int:
    """Epsilon-greedy on ``q`` with ties broken at random (:func:`shared.choice.explore`)."""
    return explore(q, rng, "epsilon", epsilon)


# -- what the jitted core reads ---------------------------------------------------------------


class SearchParams(NamedTuple):
    """The rollouts' settings (:class:`UCTPlanner`'s arguments and its :class:`Exploration`)."""

    gamma: float
    lam: float
    bonus_scale: float  # UCB1's B = max(rrange, 1) / (1 - gamma)
    max_depth: int
    coupled: bool  # one uniform draw for all of a step's features, likeliest outcomes first
    exact_k: float  # experienced outcomes weigh n / (n + exact_k) against the forest; < 0: off
    variance: float  # VANIR's weights, per summed measure (the "mean" scale already divided)
    novelty: float
    vanir_known: bool
    ee_visits: int  # explicit exploration (0: off), see Exploration
    ee_reward: float
    ee_uncertain: float
    ee_noop: float
    ee_terminal: bool
    ee_known: bool
    optimistic: bool  # BOSS-like: each step takes the best tree's outcome


class StateKey(NamedTuple):
    """A state's table key: per value ``floor((s - low) * scale + offset)`` clipped to
    ``0..radix - 1``, the digits of one mixed-radix integer."""

    low: np.ndarray
    scale: np.ndarray
    offset: np.ndarray
    radix: np.ndarray  # int64


class SearchTable(NamedTuple):
    """Per state (row ``sid``) its values and visit counts, and per (state, action) the
    model's cached prediction: reward, termination, bonus, and per feature its outcomes'
    place in the :class:`Pool`."""

    states: np.ndarray  # (cap, dim + history)
    q: np.ndarray  # (cap, actions)
    nsa: np.ndarray  # (cap, actions) N(s, a)
    ns: np.ndarray  # (cap,) N(s)
    stamp: np.ndarray  # (cap,) int64, the last rollout that reached the state
    root_count: np.ndarray  # (cap,) int64, rollouts started at the state
    pred_version: np.ndarray  # (cap, actions) int64, the model version predicted with
    pred_reward: np.ndarray  # (cap, actions)
    pred_term: np.ndarray  # (cap, actions)
    pred_bonus: np.ndarray  # (cap, actions)
    pool_offset: np.ndarray  # (cap, actions, dim) int32
    pool_len: np.ndarray  # (cap, actions, dim) int32


class Pool(NamedTuple):
    """Cached outcome distributions, one run per (state, action, feature): the outcomes
    (changes with ``relative``, else values) and their cumulative probabilities."""

    value: np.ndarray
    cum_prob: np.ndarray


class RealExperience(NamedTuple):
    """What the agent really experienced, for novelty, ``exact_k`` and explicit
    exploration: the snapshot's visited states by action (``states[start[a]:start[a + 1]]``)
    with their planner keys, counts and sums, and the sorted keys of every state visited."""

    states: np.ndarray
    start: np.ndarray
    keys: np.ndarray  # int64, empty unless a setting reads them
    counts: np.ndarray
    reward_sums: np.ndarray
    term_sums: np.ndarray
    known_keys: np.ndarray  # int64, sorted


class RolloutPath(NamedTuple):
    """One rollout's steps, for the backup."""

    sid: np.ndarray  # int64
    action: np.ndarray  # int64
    reward: np.ndarray
    first: np.ndarray  # bool: the state's first visit on this path


class Scratch(NamedTuple):
    """Buffers of one jitted call: the trees' input and one output's distribution."""

    x: np.ndarray
    values: np.ndarray
    probs: np.ndarray


# Slots of the counters array the jitted core updates in place.
STATES_USED, POOL_USED, ROLLOUT_STAMP, MODEL_VERSION, SIM_STEPS = range(5)
# Rollout status: done, or the state table / the pool must grow (or be emptied) first.
RAN, TABLE_FULL, POOL_FULL = 0, 1, 2


# -- jitted core ------------------------------------------------------------------------------


@kernel
def state_key(s, key):
    code = np.int64(0)
    for i in range(s.size):
        b = np.int64(np.floor((s[i] - key.low[i]) * key.scale[i] + key.offset[i]))
        b = min(max(b, 0), key.radix[i] - 1)
        code = code * key.radix[i] + b  # wraps (a hash) if the radix product overflows
    return code


@kernel
def visit_keys(visit_states, key):
    """The planner's key (state features only) of each real visited state."""
    out = np.empty(visit_states.shape[0], dtype=np.int64)
    for q in range(visit_states.shape[0]):
        out[q] = state_key(visit_states[q], key)
    return out


@kernel
def _index_states(states, n, keymap, key):
    """Key the first ``n`` rows of ``states`` into ``keymap`` (row index by key)."""
    for sid in range(n):
        keymap[state_key(states[sid], key)] = sid


def default_max_states(width: int, num_actions: int) -> int:
    """How many states fit in ``TABLE_BUDGET_MB``: a state of ``width`` values (features and
    history) costs its row, 6 per-action numbers and 2 int32 per (action, feature), plus
    about 64 bytes of key map."""
    per_state = 8 * width + 8 * 3 + 8 * 6 * num_actions + 8 * num_actions * width + 64
    return max(int(TABLE_BUDGET_MB * 2**20 / per_state), 4096)


@kernel(inline="always")
def _lookup_or_add(s, keymap, key, states, q, nsa, ns, pred_version, counters):
    code = state_key(s, key)
    if code in keymap:
        return keymap[code]
    sid = counters[STATES_USED]
    counters[STATES_USED] += 1
    keymap[code] = sid
    states[sid] = s
    for a in range(q.shape[1]):
        q[sid, a] = np.random.random() * 0.01
        nsa[sid, a] = 1.0
        pred_version[sid, a] = -1
    ns[sid] = 1.0
    return sid


@kernel(inline="always")
def _ucb(sid, q, nsa, ns, bonus_scale):
    best = -np.inf
    choice = 0
    log_n = np.log(ns[sid])
    for a in range(q.shape[1]):
        v = q[sid, a] + bonus_scale * 2.0 * np.sqrt(log_n / nsa[sid, a])
        if v > best:
            best = v
            choice = a
    return choice


@kernel
def _most_likely_first(values, probs, n):
    """Order the first ``n`` outcomes by probability, highest first (ties keep their
    order), so that one uniform draw picks every feature's likeliest outcomes together."""
    for i in range(1, n):
        v, p = values[i], probs[i]
        j = i - 1
        while j >= 0 and probs[j] < p:
            values[j + 1] = values[j]
            probs[j + 1] = probs[j]
            j -= 1
        values[j + 1] = v
        probs[j + 1] = p


@kernel
def _fill_joint(sid, a, sv, table, pool, forest, counters, scratch):
    """Joint effects: every feature's pool lists the joint outcomes in the same order with
    the same cumulative probabilities, so one shared draw picks one whole outcome. Returns
    (disagreement counted once per feature, probability that nothing changes)."""
    buf_v, buf_p = scratch.values, scratch.probs
    pool_value, pool_cum = pool.value, pool.cum_prob
    pool_offset, pool_len = table.pool_offset, table.pool_len
    dim, relative = forest.dim, forest.relative
    n, dis = output_distribution(forest, forest.joint_output, scratch.x, buf_v, buf_p)
    vectors = forest.joint_vectors
    p_stay = 1.0 if n == 0 else 0.0
    for q in range(n):
        row = int(buf_v[q])
        same = True
        for f in range(dim):
            if abs(vectors[row, f] - (0.0 if relative else sv[f])) > 1e-9:
                same = False
        if same:
            p_stay += buf_p[q]
    for f in range(dim):
        off = counters[POOL_USED]
        if n == 0:  # no data: the state stays put
            pool_value[off] = 0.0 if relative else sv[f]
            pool_cum[off] = 1.0
            pool_len[sid, a, f] = 1
        else:
            acc = 0.0
            for q in range(n):
                pool_value[off + q] = vectors[int(buf_v[q]), f]
                acc += buf_p[q]
                pool_cum[off + q] = acc
            pool_cum[off + n - 1] = 1.0
            pool_len[sid, a, f] = n
        pool_offset[sid, a, f] = off
        counters[POOL_USED] += pool_len[sid, a, f]
    return dis * dim, p_stay


@kernel
def _encode_state(sv, a, forest, x):
    """The trees' input for (table state ``sv``: features then history, ``a``), the state's
    relations last when the trees take them."""
    dim, n_act = forest.dim, forest.num_actions
    x[:] = 0.0
    x[:dim] = sv[:dim]
    x[dim + a] = 1.0
    for k in range(forest.history):
        h = int(sv[dim + k])
        if h >= 0:
            x[dim + n_act * (1 + k) + h] = 1.0
    base = dim + n_act * (1 + forest.history)
    if x.size > base:
        relation_bits(forest.relations, sv[:dim], x[base:])


@kernel
def _fill(sid, a, params, key, table, pool, forest, seen, counters, scratch):
    """Cache the model's prediction for (state ``sid``, action ``a``)."""
    dim, relative, episodic = forest.dim, forest.relative, forest.episodic
    x, buf_v, buf_p = scratch.x, scratch.values, scratch.probs
    pool_value, pool_cum, output_tol = pool.value, pool.cum_prob, forest.output_tol
    pool_offset, pool_len = table.pool_offset, table.pool_len
    sv = table.states[sid]
    _encode_state(sv, a, forest, x)
    dis_total = 0.0
    p_stay = 1.0  # predicted probability that the state does not change
    joint = forest.joint_output >= 0
    if joint:
        dis_total, p_stay = _fill_joint(sid, a, sv, table, pool, forest, counters, scratch)
    for f in range(dim if joint else 0, dim):  # per-feature outputs
        n, dis = output_distribution(forest, f, x, buf_v, buf_p)
        dis_total += dis
        off = counters[POOL_USED]
        if n == 0:
            pool_value[off] = 0.0 if relative else sv[f]
            pool_cum[off] = 1.0
            n = 1
        else:
            acc = 0.0
            same = 0.0 if relative else sv[f]
            p_f = 0.0
            if params.coupled:
                _most_likely_first(buf_v, buf_p, n)
            for q in range(n):
                pool_value[off + q] = buf_v[q]
                acc += buf_p[q]
                pool_cum[off + q] = acc
                if abs(buf_v[q] - same) <= output_tol[f]:
                    p_f += buf_p[q]
            pool_cum[off + n - 1] = 1.0
            p_stay *= p_f
        pool_offset[sid, a, f] = off
        pool_len[sid, a, f] = n
        counters[POOL_USED] += n
    r, dis = output_mean(forest, dim, x, buf_v, buf_p, NO_DATA_REWARD)
    dis_total += dis
    t = 0.0
    if episodic:
        t, dis = output_mean(forest, dim + 1, x, buf_v, buf_p, 0.0)
        dis_total += dis
        t = min(max(t, 0.0), 1.0)
    use_exact = params.exact_k >= 0.0
    explicit = params.ee_visits > 0
    keep_to_known = params.ee_known or params.vanir_known
    n_seen = 0  # real experiences of this pair in this (discretised) state
    code = np.int64(0)
    if use_exact or explicit or keep_to_known:
        code = state_key(sv[:dim], key)
    if use_exact or explicit:
        n_seen, r_sum, t_sum = visit_stats(code, a, seen.keys, seen.start, seen.counts,
                                           seen.reward_sums, seen.term_sums)
        if use_exact and n_seen > 0 and not np.isnan(r_sum):
            w = n_seen / (n_seen + params.exact_k)  # blend in what was seen here
            r = w * r_sum / n_seen + (1.0 - w) * r
            if episodic:
                t = w * t_sum / n_seen + (1.0 - w) * t
    known = True  # a state visited for real (checked only when a bonus is kept to those)
    if keep_to_known:
        i = np.searchsorted(seen.known_keys, code)
        known = i < seen.known_keys.size and seen.known_keys[i] == code
    bonus = 0.0
    if known or not params.vanir_known:
        bonus = params.variance * dis_total
        if params.novelty != 0.0:
            bonus += params.novelty * novelty_distance(sv[:dim], a, seen.states, seen.start,
                                                       forest.lows, forest.highs)
    if explicit and dis_total >= params.ee_uncertain and p_stay >= params.ee_noop:
        if n_seen < params.ee_visits and (known or not params.ee_known):
            if params.ee_terminal:  # R-Max: the pair ends the rollout worth ee_reward / (1 - g)
                bonus = params.ee_reward / (1.0 - params.gamma) - r
                t = 1.0
            elif r + bonus < params.ee_reward:
                bonus = params.ee_reward - r
    table.pred_reward[sid, a] = r
    table.pred_term[sid, a] = t
    table.pred_bonus[sid, a] = bonus
    table.pred_version[sid, a] = counters[MODEL_VERSION]


@kernel(inline="always")
def _landing_value(s, s_try, a, n_hist, key, keymap, q, lows, highs, s_land):
    """max_a Q of the state a rollout lands in (into ``s_land``) from ``s`` when the
    features come out as ``s_try[:dim]`` (out of bounds: the features stay put; the action
    enters the history); 0, a new state's value, when the search table does not hold it."""
    dim = lows.size
    s_land[:] = s_try
    for f in range(dim):
        if s_try[f] < lows[f] - OUT_OF_BOUNDS_EPS or s_try[f] > highs[f] + OUT_OF_BOUNDS_EPS:
            s_land[:dim] = s[:dim]
            break
    if n_hist > 0:
        for k in range(n_hist - 1, 0, -1):
            s_land[dim + k] = s[dim + k - 1]
        s_land[dim] = a
    code = state_key(s_land, key)
    if code in keymap:
        return q[keymap[code]].max()
    return 0.0


@kernel(inline="always")
def _from_pool(sid, a, f, u, table, pool):
    """The outcome a uniform ``u`` picks from (``sid``, ``a``)'s cached run of feature ``f``."""
    off, n = table.pool_offset[sid, a, f], table.pool_len[sid, a, f]
    return pool.value[off + draw_index(pool.cum_prob[off:off + n], n, u, True)]


@kernel(inline="always")
def _tree_successor(sid, a, s, k, table, pool, forest, view, scratch, s_try):
    """Tree ``k``'s next features for (``s``, ``a``) into ``s_try`` (the trees' input already
    in ``scratch.x``): one draw from each C4.5 leaf, an M5 tree's prediction as it is; an
    empty tree's output drawn from the forest's cached average."""
    dim, relative = forest.dim, forest.relative
    x, buf_v, buf_p = scratch.x, scratch.values, scratch.probs
    if forest.joint_output >= 0:  # one outcome for all the features
        n = tree_distribution(view, forest.joint_output, k, x, buf_v, buf_p)
        u = np.random.random()
        row = int(buf_v[draw_index(buf_p, n, u, False)]) if n > 0 else -1
        for f in range(dim):
            v = forest.joint_vectors[row, f] if row >= 0 else _from_pool(sid, a, f, u, table,
                                                                         pool)
            s_try[f] = s[f] + v if relative else v
        return
    for f in range(dim):
        n = tree_distribution(view, f, k, x, buf_v, buf_p)
        u = np.random.random()
        v = buf_v[draw_index(buf_p, n, u, False)] if n > 0 else _from_pool(sid, a, f, u, table,
                                                                           pool)
        s_try[f] = s[f] + v if relative else v


@kernel(inline="always")
def _optimistic_outcome(sid, a, s, gamma, key, keymap, table, pool, forest, view, scratch,
                        s_try, s_land, s_best):
    """BOSS-like: tree k of every output taken together as model k, the step's outcome of
    the model worth the most, r_k + gamma (1 - t_k) max_a Q(s'_k) on the search table's
    current values. Its features into ``s_best``; returns (r_k, t_k). An output whose tree k
    is empty answers with the forest's cached average (the pool's draw, the cached reward
    and termination); a C4.5 tree's outcome is one draw from its leaf."""
    dim = forest.dim
    x, buf_v, buf_p = scratch.x, scratch.values, scratch.probs
    _encode_state(table.states[sid], a, forest, x)  # as _fill: the state's table entry
    best, best_r, best_t = -np.inf, 0.0, 0.0
    for k in range(view.c45_root.shape[1]):
        r, has = tree_mean(view, dim, k, x, buf_v, buf_p)
        if not has:
            r = table.pred_reward[sid, a]
        t = 0.0
        if forest.episodic:
            t, has = tree_mean(view, dim + 1, k, x, buf_v, buf_p)
            t = min(max(t, 0.0), 1.0) if has else table.pred_term[sid, a]
        _tree_successor(sid, a, s, k, table, pool, forest, view, scratch, s_try)
        value = r + gamma * (1.0 - t) * _landing_value(s, s_try, a, forest.history, key,
                                                       keymap, table.q, forest.lows,
                                                       forest.highs, s_land)
        if value > best:
            best, best_r, best_t = value, r, t
            s_best[:dim] = s_try[:dim]
    return best_r, best_t


@kernel
def _rollouts(n_roll, root, params, key, keymap, table, pool, forest, view, seen, counters,
              path):
    """Run up to ``n_roll`` rollouts from ``root``; returns (status, rollouts done), status
    TABLE_FULL or POOL_FULL when the state table or the prediction pool must grow first."""
    gamma, lam, max_depth = params.gamma, params.lam, params.max_depth
    dim, n_hist, relative = forest.dim, forest.history, forest.relative
    need = forest.max_outcomes
    # One draw for all of a step's features (joint effects: the pools are laid out so).
    coupled = params.coupled or forest.joint_output >= 0
    may_end = forest.episodic or params.ee_terminal
    # Members read once: a member read in a loop costs a reference count each time.
    states, q, nsa, ns = table.states, table.q, table.nsa, table.ns
    stamp, root_count = table.stamp, table.root_count
    pred_version, pred_reward, pred_term, pred_bonus = (
        table.pred_version, table.pred_reward, table.pred_term, table.pred_bonus)
    pool_offset, pool_len, pool_value, pool_cum = (
        table.pool_offset, table.pool_len, pool.value, pool.cum_prob)
    path_sid, path_action, path_reward, path_first = path.sid, path.action, path.reward, path.first
    bonus_scale = params.bonus_scale
    lows, highs = forest.lows, forest.highs
    d_all = dim + n_hist
    s = np.empty(d_all)
    s2 = np.empty(d_all)
    optimistic = params.optimistic
    # Optimistic: a tree's successor, where the rollout would land, the best tree's features.
    s_try, s_land, s_best = np.empty(d_all), np.empty(d_all), np.empty(d_all)
    scratch = Scratch(np.empty(forest.n_inputs), np.empty(need), np.empty(need))
    done = 0
    steps = 0
    for _ in range(n_roll):
        if counters[STATES_USED] + max_depth + 1 > states.shape[0]:
            counters[SIM_STEPS] += steps
            return TABLE_FULL, done
        if counters[POOL_USED] + (max_depth + 1) * dim * need > pool_value.size:
            counters[SIM_STEPS] += steps
            return POOL_FULL, done
        counters[ROLLOUT_STAMP] += 1
        st = counters[ROLLOUT_STAMP]
        s[:] = root
        depth = 0
        terminal = False
        tail = 0.0
        while True:
            sid = _lookup_or_add(s, keymap, key, states, q, nsa, ns, pred_version, counters)
            if depth == 0:
                root_count[sid] += 1
            if depth >= max_depth:
                tail = q[sid].max()
                break
            a = _ucb(sid, q, nsa, ns, bonus_scale)
            if pred_version[sid, a] != counters[MODEL_VERSION]:
                _fill(sid, a, params, key, table, pool, forest, seen, counters, scratch)
            reward, p_end = pred_reward[sid, a], pred_term[sid, a]
            if optimistic:
                reward, p_end = _optimistic_outcome(sid, a, s, gamma, key, keymap, table, pool,
                                                    forest, view, scratch, s_try, s_land,
                                                    s_best)
            path_sid[depth] = sid
            path_action[depth] = a
            path_reward[depth] = reward + pred_bonus[sid, a]
            path_first[depth] = stamp[sid] != st
            stamp[sid] = st
            depth += 1
            if may_end and np.random.random() < p_end:
                terminal = True
                break
            inside = True
            u = np.random.random()  # coupled: this one draw serves every feature
            for f in range(dim):
                if optimistic:
                    s2[f] = s_best[f]
                else:
                    off = pool_offset[sid, a, f]
                    n = pool_len[sid, a, f]
                    if f > 0 and not coupled:
                        u = np.random.random()
                    k = 0
                    while k < n - 1 and u >= pool_cum[off + k]:
                        k += 1
                    v = pool_value[off + k]
                    s2[f] = s[f] + v if relative else v
                if s2[f] < lows[f] - OUT_OF_BOUNDS_EPS or s2[f] > highs[f] + OUT_OF_BOUNDS_EPS:
                    inside = False
            if n_hist > 0:
                for k in range(n_hist - 1, 0, -1):
                    s2[dim + k] = s[dim + k - 1]
                s2[dim] = a
            if inside:
                s[:] = s2
            elif n_hist > 0:  # the features stay put, the action still enters the history
                s[dim:] = s2[dim:]
        steps += depth
        g = tail
        for k in range(depth - 1, -1, -1):
            if terminal and k == depth - 1:
                target = path_reward[k]
            else:
                target = path_reward[k] + gamma * g
            sid = path_sid[k]
            a = path_action[k]
            if path_first[k]:
                nsa[sid, a] += 1.0
                ns[sid] += 1.0
                q[sid, a] += 10.0 / (nsa[sid, a] + 10.0) * (target - q[sid, a])
            g = lam * target + (1.0 - lam) * q[sid].max()
        done += 1
    counters[SIM_STEPS] += steps
    return RAN, done


# -- Python planner ---------------------------------------------------------------------------



def _new_keymap() -> Any:
    """An empty numba dict of state key to table row (the search's index). numba is
    imported here, on a planner's first search, not with the module."""
    import numba as nb

    return nb.typed.Dict.empty(nb.types.int64, nb.types.int64)

class UCTPlanner:
    def __init__(
        self,
        spec: EnvSpec,
        gamma: float = 0.99,
        lam: float = 0.1,
        max_depth: int = 200,
        seed: int = 0,
        exploration: Exploration | None = None,
        history: int = 0,
        nstates: int | list[int] | tuple[int, ...] = 10,
        max_states: int | None = None,
        exact_k: float | None = None,
        exact_stays: bool = False,
        coupled: bool = False,
    ) -> None:
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        if max_depth < 1:
            raise ValueError(f"max_depth must be >= 1, got {max_depth}")
        if max_states is None:
            max_states = default_max_states(spec.dim + history, spec.num_actions)
        if max_states < 4 * (max_depth + 1):
            raise ValueError(f"max_states must be at least 4 x (max_depth + 1) = "
                             f"{4 * (max_depth + 1)} so one rollout fits after an eviction, "
                             f"got {max_states}")
        if exact_k is not None and not exact_k >= 0:
            raise ValueError(f"exact_k must be >= 0 (or None: off), got {exact_k}")
        self.max_states = int(max_states)
        # Experienced outcomes over generalised ones: a (state, action) seen n times in that
        # (discretised) state plans with its observed mean reward and termination weighted
        # n / (n + exact_k) against the forest's prediction. None: the forest alone.
        self.exact_k = exact_k
        # Value the root's certain no-ops exactly (see q_values) instead of by rollouts.
        self.exact_stays = bool(exact_stays)
        # Sample a rollout step's features with one shared uniform draw, each feature's
        # outcomes ordered likeliest first: the features' marginals stay the forests', but
        # their likely outcomes come together (a move that succeeds moves every feature it
        # changes), where independent draws combine outcomes no real state has.
        self.coupled = bool(coupled)
        self.evicted_states = 0  # states dropped from the full table, in all
        self.spec = spec
        self.gamma, self.lam, self.max_depth = gamma, lam, max_depth
        self.exploration = exploration or Exploration()
        self.history = history
        self.dim = spec.dim
        self.num_actions = spec.num_actions
        seed_sampler(seed)
        self.nstates = resolve_nstates(nstates, self.dim)
        self._key = _state_key(spec, self.nstates, history)
        self._keymap = _new_keymap()
        self._alloc(self.max_states)
        self._pool = Pool(np.zeros(1 << 16), np.zeros(1 << 16))
        self._counters = np.zeros(5, dtype=np.int64)  # by STATES_USED, POOL_USED, ...
        self._path = RolloutPath(np.zeros(max_depth + 1, np.int64),
                                 np.zeros(max_depth + 1, np.int64), np.zeros(max_depth + 1),
                                 np.zeros(max_depth + 1, np.bool_))
        self._params = self._search_params(self.exploration)
        self.seed = seed
        self.episode = 0  # the episode a sampled model was drawn for
        self.sampled_trees: np.ndarray | None = None  # sampled: per output, its tree
        self._snapshot: ForestSnapshot | None = None
        self.model_version: Any = None
        # The env's relations compiled, once a model's trees take them as inputs.
        self._env_relations: RelationArrays | None = None

    def _search_params(self, ex: Exploration) -> SearchParams:
        spec = self.spec
        variance, novelty = ex.variance, ex.novelty
        if ex.vanir_scale == "mean":  # the jitted core sums; averaging is a fixed weight
            variance /= self.dim + 1 + int(spec.episodic)
            novelty /= self.dim
        return SearchParams(
            gamma=float(self.gamma), lam=float(self.lam),
            bonus_scale=max(spec.reward_range, 1.0) / (1.0 - self.gamma),
            max_depth=int(self.max_depth),
            coupled=self.coupled, exact_k=-1.0 if self.exact_k is None else float(self.exact_k),
            variance=float(variance), novelty=float(novelty), vanir_known=bool(ex.vanir_known),
            ee_visits=int(ex.ee_visits),
            ee_reward=float(spec.reward_max if ex.ee_reward is None else ex.ee_reward),
            ee_uncertain=float(ex.ee_uncertain), ee_noop=float(ex.ee_noop),
            ee_terminal=bool(ex.ee_terminal), ee_known=bool(ex.ee_known),
            optimistic=ex.model == "optimistic",
        )

    def set_exploration(self, exploration: Exploration) -> None:
        """Plan from now with ``exploration`` (LEO's arm for the episode). The values
        learned so far stay; the cached predictions (their bonuses) go stale and the visit
        counts are capped, as after a new model, so the new rule's bonuses move them."""
        if exploration.model != "average":
            raise ValueError("set_exploration: only rules on the averaged model can be "
                             f"switched to, not model {exploration.model!r}")
        if self.exploration.model != "average":
            raise ValueError("set_exploration: the planner plans on a "
                             f"{self.exploration.model} model")
        if exploration == self.exploration:
            return
        self.exploration = exploration
        self._params = self._search_params(exploration)
        if self._snapshot is not None:
            self._seen = self._real_experience(self._snapshot)
            self._model_changed()

    def _alloc(self, cap: int) -> None:
        """The whole table at once, all zeros: the OS maps zeroed pages only when a row is
        first written, so memory grows with the states reached, and never by copying."""
        d, a, f = self.dim + self.history, self.num_actions, self.dim
        self._table = SearchTable(
            states=np.zeros((cap, d)), q=np.zeros((cap, a)),
            nsa=np.zeros((cap, a)),  # a row's counts are set when its state is added
            ns=np.zeros(cap), stamp=np.zeros(cap, np.int64), root_count=np.zeros(cap, np.int64),
            # Cached prediction versions start at 0, always stale (set_model makes it >= 1);
            # pool offsets and lengths in int32: they are most of a state's bytes.
            pred_version=np.zeros((cap, a), np.int64), pred_reward=np.zeros((cap, a)),
            pred_term=np.zeros((cap, a)), pred_bonus=np.zeros((cap, a)),
            pool_offset=np.zeros((cap, a, f), np.int32), pool_len=np.zeros((cap, a, f), np.int32),
        )

    # The search tree as uct_core reads it (read-only views).
    @property
    def _states(self) -> np.ndarray:
        return self._table.states

    @property
    def _q(self) -> np.ndarray:
        return self._table.q

    @property
    def _ns(self) -> np.ndarray:
        return self._table.ns

    def _evict(self) -> None:
        """Keep the half of the states a rollout reached most recently (the root, reached
        by every rollout, always stays); the rest and their values are forgotten."""
        n = int(self._counters[STATES_USED])
        keep = np.sort(np.argsort(self._table.stamp[:n], kind="stable")[n - n // 2:])
        for arr in self._table:
            arr[: keep.size] = arr[keep]
        self._counters[STATES_USED] = keep.size
        self._keymap = _new_keymap()
        _index_states(self._table.states, keep.size, self._keymap, self._key)
        self.evicted_states += n - keep.size

    def _grow_pool(self) -> None:
        self._pool = Pool(*(np.concatenate([arr, np.zeros_like(arr)]) for arr in self._pool))

    # -- model ----------------------------------------------------------------------------

    def set_model(self, model: ForestSnapshot | Any, version: Any = None) -> None:
        """Plan against ``model`` (a :class:`ForestSnapshot` or anything with ``snapshot()``).

        A new ``version`` (or None, meaning always new) marks every cached prediction stale
        and caps the visit counts.
        """
        snap = model if isinstance(model, ForestSnapshot) else model.snapshot()
        if snap.dim != self.dim or snap.num_actions != self.num_actions or \
                snap.history != self.history:
            raise ValueError("model does not match the planner's spec/history")
        if version is not None and version == self.model_version and self._snapshot is not None:
            return
        if snap.relations and self._env_relations is None:  # compiled once: the env is fixed
            self._env_relations = relations_for(self.spec.objects, snap.relations)
        self._full_forest = snap.arrays(self._env_relations if snap.relations else None)
        self._snapshot = snap
        self.model_version = version
        self._forest = self._planned_forest()
        self._view = tree_view(self._forest)
        self._seen = self._real_experience(snap)
        self._model_changed()

    def _planned_forest(self) -> ForestArrays:
        """The forest rollouts query: the whole forest, or (sampled) the episode's trees."""
        forest = self._full_forest
        if self.exploration.model != "sampled":
            return forest
        self.sampled_trees = draw_trees(self.seed, self.episode, forest.c45_root.shape[0],
                                        forest.c45_root.shape[1])
        return one_tree_per_output(forest, self.sampled_trees)

    def _model_changed(self) -> None:
        """Every cached prediction stale, the visit counts capped so new information can
        move the values."""
        self._counters[MODEL_VERSION] += 1
        self._counters[POOL_USED] = 0  # so the pool can be reused from the start
        n = int(self._counters[STATES_USED])
        t = self._table
        np.minimum(t.nsa[:n], COUNT_CAP, out=t.nsa[:n])
        np.minimum(t.ns[:n], COUNT_CAP * self.num_actions, out=t.ns[:n])

    def begin_episode(self, episode: int) -> None:
        """A new episode starts: with the sampled model, plan on newly drawn trees (drawn
        from the seed and ``episode``, so an episode always gets the same ones)."""
        if episode == self.episode:
            return
        self.episode = episode
        if self.exploration.model == "sampled" and self._snapshot is not None:
            self._forest = self._planned_forest()
            self._view = tree_view(self._forest)
            self._model_changed()

    def _real_experience(self, snap: ForestSnapshot) -> RealExperience:
        """The snapshot's real visits, keyed by planner state where a setting reads them."""
        ex = self.exploration
        keys = np.zeros(0, np.int64)
        counts, rewards, terms = np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        if ex.ee_visits > 0 or self.exact_k is not None or ex.vanir_known:
            keys = visit_keys(snap.visit_states, self._key)
            counts, rewards, terms = snap.visit_counts, snap.visit_rewards, snap.visit_terms
        return RealExperience(snap.visit_states, snap.visit_start, keys, counts, rewards,
                              terms, np.unique(keys))

    # -- planning -------------------------------------------------------------------------

    def _root(self, state: Any, history: Any) -> np.ndarray:
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.dim,):
            raise ValueError(f"state must have shape ({self.dim},)")
        h = np.full(self.history, -1.0)
        hh = np.asarray(history, dtype=np.float64)[: self.history]
        h[: hh.size] = hh
        return np.r_[s, h]

    def plan(self, root_state: Any, max_rollouts: int | None = None,
             deadline_s: float | None = None, history: Any = ()) -> int:
        """Rollouts from ``root_state`` until ``max_rollouts`` are done or ``deadline_s``
        (a ``time.perf_counter()`` instant) passes; returns the number done."""
        if self._snapshot is None:
            raise RuntimeError("set_model() before plan()")
        if max_rollouts is None and deadline_s is None:
            raise ValueError("give max_rollouts, deadline_s or both")
        root = self._root(root_state, history)
        ex = self.exploration
        if (ex.ee_known and ex.ee_visits > 0) or ex.vanir_known:
            self._know_root(root)
        total = 0
        while max_rollouts is None or total < max_rollouts:
            if deadline_s is not None and time.perf_counter() >= deadline_s:
                break
            want = _CHUNK if deadline_s is not None else max_rollouts - total
            if max_rollouts is not None:
                want = min(want, max_rollouts - total)
            status, done = _rollouts(want, root, self._params, self._key, self._keymap,
                                     self._table, self._pool, self._forest, self._view,
                                     self._seen,
                                     self._counters, self._path)
            total += int(done)
            if status == TABLE_FULL:
                self._evict()
            elif status == POOL_FULL:
                self._grow_pool()
        return total

    def _know_root(self, root: np.ndarray) -> None:
        """The root is a real state even before any action is taken in it: add it to the
        known states, and drop its cached predictions made while it was not."""
        known = self._seen.known_keys
        code = state_key(root[: self.dim], self._key)
        i = int(np.searchsorted(known, code))
        if i < known.size and known[i] == code:
            return
        self._seen = self._seen._replace(known_keys=np.insert(known, i, code))
        sid = int(self._keymap.get(state_key(root, self._key), -1))
        if sid >= 0:
            self._table.pred_version[sid, :] = 0

    # -- reading values -------------------------------------------------------------------

    def _sid(self, state: Any, history: Any) -> int:
        code = state_key(self._root(state, history), self._key)
        return int(self._keymap.get(code, -1))

    def q_values(self, state: Any, history: Any = ()) -> np.ndarray:
        """Q(s, .) (zeros for a state never planned from or through).

        With ``exact_stays``, an action the model is sure leaves the state as it is (a
        pickup where nothing lies, a move into a wall) is worth its reward r plus gamma
        V(s), with V(s) the best other action's value or, if staying pays more, the best
        such r / (1 - gamma): exactly, where its rollouts only estimate it. Where rewards
        are sparse the noise of that estimate (a maximum over noisy values) makes "wait
        here" look best, so the agent stands still pressing a button instead of walking
        to what it plans for.
        """
        sid = self._sid(state, history)
        if sid < 0:
            return np.zeros(self.num_actions)
        t = self._table
        q = t.q[sid].copy()
        if not self.exact_stays:
            return q
        stay = self._certain_stays(sid)
        if stay.any() and not stay.all():
            r_stay = t.pred_reward[sid, stay] + t.pred_bonus[sid, stay]
            v = max(q[~stay].max(), r_stay.max() / (1.0 - self.gamma))
            q[stay] = r_stay + self.gamma * v
        return q

    def _certain_stays(self, sid: int) -> np.ndarray:
        """Per action: the current model predicts, with certainty, no change of state and
        no termination (False wherever the cached prediction is stale, and always with an
        action history, which every action changes)."""
        stay = np.zeros(self.num_actions, dtype=bool)
        if self.history or self._snapshot is None:
            return stay
        t = self._table
        tol = self._forest.output_tol
        relative = self._forest.relative
        s = t.states[sid, : self.dim]
        for a in range(self.num_actions):
            if t.pred_version[sid, a] != self._counters[MODEL_VERSION] or \
                    t.pred_term[sid, a] > 0.0:
                continue
            same = True
            for f in range(self.dim):
                off, n = int(t.pool_offset[sid, a, f]), int(t.pool_len[sid, a, f])
                vals = self._pool.value[off: off + n]
                target = 0.0 if relative else s[f]
                if np.any(np.abs(vals - target) > tol[f]):
                    same = False
                    break
            stay[a] = same
        return stay

    def counts(self, state: Any, history: Any = ()) -> tuple[np.ndarray, float]:
        """(N(s, .), N(s)); counts start at 1."""
        sid = self._sid(state, history)
        if sid < 0:
            return np.ones(self.num_actions), 1.0
        return self._table.nsa[sid].copy(), float(self._table.ns[sid])

    def rollouts_from(self, state: Any, history: Any = ()) -> int:
        sid = self._sid(state, history)
        return int(self._table.root_count[sid]) if sid >= 0 else 0

    @property
    def num_states(self) -> int:
        return int(self._counters[STATES_USED])

    @property
    def simulated_steps(self) -> int:
        return int(self._counters[SIM_STEPS])


def _state_key(spec: EnvSpec, bins: list[int], history: int) -> StateKey:
    """Discrete features round, continuous ones fall in ``bins`` bins, history entries
    (-1 = none) take num_actions + 1 values."""
    low, scale, off, radix = [], [], [], []
    for f, lo, hi, n in zip(spec.features, spec.lows, spec.highs, bins, strict=True):
        if f.discrete:
            low.append(lo), scale.append(1.0), off.append(0.5)
            radix.append(int(round(hi - lo)) + 1)
        else:
            low.append(lo), scale.append(n / max(hi - lo, 1e-12)), off.append(0.0)
            radix.append(n)
    for _ in range(history):
        low.append(-1.0), scale.append(1.0), off.append(0.5)
        radix.append(spec.num_actions + 1)
    return StateKey(np.array(low), np.array(scale), np.array(off), np.array(radix, np.int64))
