"""A TEXPLORE forest's averaged predictions written out as a tabular model.

Where the state space is discrete and small enough to list (Taxi, a binned Mountain Car),
value iteration on the forest's expected model gives its action values exactly, where UCT
estimates them from sampled rollouts. The sampling noise matters when actions differ by
little: on a binned Mountain Car a push changes the velocity bin a few times in a hundred,
so the action values of a bin differ by tenths while a few hundred rollouts estimate each
to within a few units, and the greedy choice flips from step to step.

The table holds every state reachable from the seed states under the model's predictions
(the product of the per-feature distributions, the forest's own independence assumption),
up to ``max_states``. A successor beyond that bound is mapped back to its source state, so
the table stays closed; the caller learns how many were (``clipped``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared.description import EnvSpec
from shared.forest.format import ForestSnapshot
from shared.forest.inference import NO_DATA_REWARD, encode_input, output_distribution, output_mean
from shared.kernels import kernel
from shared.relation_kernel import RelationArrays, relation_bits
from shared.snapshots.tabular import TabularModel, state_key

# Successor probabilities below this are dropped (and the rest renormalised): a product of
# per-feature distributions has many negligible corners.
MIN_PROB = 1e-6
# At most this many successors per (state, action).
MAX_SUCCESSORS = 4096
# States expanded per jitted call: a call's fixed cost (typing its arguments) is a fifth of
# one state's expansion on Taxi.
EXPAND_BATCH = 8


class ForestTable(NamedTuple):
    model: TabularModel
    clipped: int  # successors beyond max_states, mapped back to their source state


class Expansion(NamedTuple):
    """One state's expansion, per action ``a``: ``count[a]`` successors
    ``succ[a, :count[a]]`` with probabilities ``prob[a, :count[a]]``, the expected reward and
    the termination probability (for a batch of states, each array has a leading axis)."""

    succ: np.ndarray  # (actions, MAX_SUCCESSORS, dim)
    prob: np.ndarray  # (actions, MAX_SUCCESSORS)
    count: np.ndarray  # (actions,) int64
    reward: np.ndarray  # (actions,)
    term: np.ndarray  # (actions,)


class ExpandScratch(NamedTuple):
    """Working buffers of :func:`_expand`: the successors being combined, and one output's
    distribution."""

    succ: np.ndarray  # (MAX_SUCCESSORS, dim)
    prob: np.ndarray  # (MAX_SUCCESSORS,)
    values: np.ndarray  # (forest.max_outcomes,)
    probs: np.ndarray


def check_tabulable(spec: EnvSpec, history: int) -> None:
    """ValueError unless value iteration can list this spec's states from a forest."""
    continuous = [f.name for f in spec.features if not f.discrete]
    if continuous:
        raise ValueError(
            "planner.algorithm = \"value_iteration\" with the texplore learner needs discrete "
            f"features; {', '.join(continuous)} are continuous (discretise them with the env "
            "option bins=N, or use planner.algorithm = \"uct\")")
    if history:
        raise ValueError("planner.algorithm = \"value_iteration\" with the texplore learner "
                         "does not plan over action histories; use planner.algorithm = \"uct\" "
                         "for learner.options.history > 0")


@kernel
def _expand(forest, state, lows, highs, min_prob, out, scratch):
    """Every action's expected reward, termination and joint successor distribution from
    ``state`` into ``out`` (an :class:`Expansion`, each action's probabilities summing to
    1): the product of the features' predicted distributions, values rounded and clipped to
    ``lows..highs``, joint outcomes below ``min_prob`` dropped. At most MAX_SUCCESSORS
    outcomes are kept (the first met); the rest's mass is renormalised away."""
    succ, prob, count, reward, term = out.succ, out.prob, out.count, out.reward, out.term
    scratch_s, scratch_p, buf_v, buf_p = scratch.succ, scratch.prob, scratch.values, \
        scratch.probs
    num_actions, dim, relative = forest.num_actions, forest.dim, forest.relative
    joint, joint_vectors = forest.joint_output, forest.joint_vectors
    cap = succ.shape[1]
    no_history = np.empty(0, dtype=np.int64)
    vals = np.empty(buf_v.size)
    ps = np.empty(buf_v.size)
    bits = np.empty(forest.relations.alt_start.size - 1)  # the state's relation inputs
    relation_bits(forest.relations, state, bits)
    for a in range(num_actions):
        x = encode_input(state, a, no_history, num_actions, 0, bits)
        reward[a], _ = output_mean(forest, dim, x, buf_v, buf_p, NO_DATA_REWARD)
        t = 0.0
        if forest.episodic:
            t, _ = output_mean(forest, dim + 1, x, buf_v, buf_p, 0.0)
        term[a] = min(max(t, 0.0), 1.0)
        k = 1
        succ[a, 0, :] = state
        prob[a, 0] = 1.0
        if joint >= 0:  # joint effects: the outcomes are the successors
            n, _ = output_distribution(forest, joint, x, buf_v, buf_p)
            k = max(min(n, cap), 1)
            for q in range(min(n, cap)):
                row = joint_vectors[int(buf_v[q])]
                inside = True
                for f in range(dim):
                    v = np.rint(state[f] + row[f] if relative else row[f])
                    succ[a, q, f] = v
                    inside = inside and lows[f] <= v <= highs[f]
                if not inside:  # as UCT's rollouts: a step out of the ranges stays put
                    succ[a, q, :] = state
                prob[a, q] = buf_p[q]
        for f in range(dim if joint >= 0 else 0, dim):  # per-feature outputs
            n, _ = output_distribution(forest, f, x, buf_v, buf_p)
            nv = 0
            if n == 0:  # no data: the feature stays put
                vals[0] = state[f]
                ps[0] = 1.0
                nv = 1
            for q in range(n):
                v = buf_v[q] + (state[f] if relative else 0.0)
                v = min(max(np.rint(v), lows[f]), highs[f])
                if nv > 0 and vals[nv - 1] == v:  # sorted, so equal values are adjacent
                    ps[nv - 1] += buf_p[q]
                else:
                    vals[nv] = v
                    ps[nv] = buf_p[q]
                    nv += 1
            m = 0
            for j in range(k):
                for q in range(nv):
                    w = prob[a, j] * ps[q]
                    if w < min_prob or m >= cap:
                        continue
                    scratch_s[m, :] = succ[a, j, :]
                    scratch_s[m, f] = vals[q]
                    scratch_p[m] = w
                    m += 1
            if m == 0:  # every outcome negligible: keep the likeliest alone
                best = 0
                for q in range(nv):
                    if ps[q] > ps[best]:
                        best = q
                scratch_s[0, :] = succ[a, 0, :]
                scratch_s[0, f] = vals[best]
                scratch_p[0] = prob[a, 0]
                m = 1
            succ[a, :m, :] = scratch_s[:m, :]
            prob[a, :m] = scratch_p[:m]
            k = m
        total = 0.0
        for j in range(k):
            total += prob[a, j]
        for j in range(k):
            prob[a, j] /= total
        count[a] = k


@kernel
def _expand_all(forest, states, lows, highs, min_prob, out, scratch):
    """:func:`_expand` for every row of ``states``, into row b of each array of ``out``."""
    for b in range(states.shape[0]):
        one = Expansion(out.succ[b], out.prob[b], out.count[b], out.reward[b], out.term[b])
        _expand(forest, states[b], lows, highs, min_prob, one, scratch)


def tabulate(snap: ForestSnapshot, spec: EnvSpec, seeds: np.ndarray,
             max_states: int, relations: RelationArrays | None = None) -> ForestTable:
    """The forest's expected model over the states reachable from ``seeds`` (rows in order:
    the seeds first, deduplicated, then states as they are reached); ``relations`` the
    env's, compiled, when the trees take them as inputs (``snap.relations`` > 0)."""
    lows = np.array([f.min for f in spec.features], dtype=np.float64)
    highs = np.array([f.max for f in spec.features], dtype=np.float64)
    na = spec.num_actions
    index: dict[bytes, int] = {}
    states: list[np.ndarray] = []

    def add(state: np.ndarray) -> int | None:
        key = state_key(state)
        row = index.get(key)
        if row is None and len(states) < max_states:
            row = index[key] = len(states)
            states.append(state)
        return row

    for s in np.asarray(seeds, dtype=np.float64).reshape(-1, spec.dim):
        add(np.clip(np.rint(s), lows, highs))
    forest = snap.arrays(relations)
    batch = EXPAND_BATCH
    out = Expansion(np.empty((batch, na, MAX_SUCCESSORS, spec.dim)),
                    np.empty((batch, na, MAX_SUCCESSORS)), np.empty((batch, na), dtype=np.int64),
                    np.empty((batch, na)), np.empty((batch, na)))
    scratch = ExpandScratch(np.empty((MAX_SUCCESSORS, spec.dim)), np.empty(MAX_SUCCESSORS),
                            np.empty(forest.max_outcomes), np.empty(forest.max_outcomes))
    reward: list[np.ndarray] = []
    terminal: list[np.ndarray] = []
    src: list[int] = []
    act: list[int] = []
    dst: list[int] = []
    w: list[float] = []
    clipped = 0
    i = 0
    while i < len(states):
        # The next states already listed: an expansion depends on its state alone, so
        # expanding them together lists new states in the same order as one by one.
        todo = np.array(states[i: i + batch])
        _expand_all(forest, todo, lows, highs, MIN_PROB, out, scratch)
        for b in range(todo.shape[0]):
            succ, prob, count, r_row, t_row = (arr[b] for arr in out)
            reward.append(r_row.copy())
            terminal.append(t_row.copy())
            for a in range(na):
                alive = 1.0 - t_row[a]
                merged: dict[int, float] = {}
                for j in range(count[a]):
                    row = add(succ[a, j].copy())
                    if row is None:
                        clipped += 1
                        row = i
                    merged[row] = merged.get(row, 0.0) + prob[a, j] * alive
                for row, p in merged.items():
                    src.append(i)
                    act.append(a)
                    dst.append(row)
                    w.append(p)
            i += 1
    n = len(states)
    model = TabularModel(
        states=np.array(states, dtype=np.float64).reshape(n, spec.dim),
        known=np.ones((n, na), dtype=bool),
        reward=np.array(reward, dtype=np.float64).reshape(n, na),
        terminal=np.array(terminal, dtype=np.float64).reshape(n, na),
        trans_src=np.array(src, dtype=np.int64),
        trans_action=np.array(act, dtype=np.int64),
        trans_dst=np.array(dst, dtype=np.int64),
        trans_prob=np.array(w, dtype=np.float64),
    )
    return ForestTable(model, clipped)


def explore(model: TabularModel, snap: ForestSnapshot, ee_visits: int, ee_reward: float,
            ee_noop: float, exact_k: float | None, taken: np.ndarray | None = None,
            ee_unsure: bool = False) -> tuple[TabularModel, np.ndarray]:
    """The table with TEXPLORE's planning adjustments, as UCT applies them per rollout step:

    - ``exact_k``: a pair experienced n times plans with the experienced mean reward and
      termination blended in, weight n / (n + exact_k) (terminations only where the forest
      leaves some mass to successors, which are rescaled to keep the row a distribution);
    - explicit exploration: a pair experienced fewer than ``ee_visits`` times in that exact
      state, which the table says leaves the state unchanged with probability at least
      ``ee_noop``, plans with reward max(predicted, ``ee_reward``); ``taken`` (states x
      actions) are counts seen elsewhere (the planner's own observations), the larger of
      the two counts decides;
    - ``ee_unsure``: also an untried pair the table does not call a no-op when its expected
      reward lies well inside the range the action's rewards took where it was tried (the
      trees are split between its outcomes: a pickup at the passenger's cell in a context
      not seen, which the change trees call a success while most reward trees still say
      -10). Without it such a pair plans with the split reward, worse than a move, and is
      put off as long as any other untried pair is in reach.

    Returns the adjusted table and the experience counts it used (states x actions).
    """
    na = model.num_actions
    seen = np.zeros((model.num_states, na))
    r_sum = np.zeros((model.num_states, na))
    t_sum = np.zeros((model.num_states, na))
    counts = snap.visit_counts
    for a in range(na):
        for q in range(int(snap.visit_start[a]), int(snap.visit_start[a + 1])):
            row = model.index_of(snap.visit_states[q])
            if row is None:
                continue
            n = 1.0 if counts is None else float(counts[q])
            seen[row, a] += n
            if snap.visit_rewards is not None:
                r_sum[row, a] += float(snap.visit_rewards[q])
                t_sum[row, a] += float(snap.visit_terms[q])
    reward = model.reward.copy()
    terminal = model.terminal.copy()
    prob = model.trans_prob.copy()
    if exact_k is not None and snap.visit_rewards is not None:
        w = np.divide(seen, seen + exact_k, out=np.zeros_like(seen), where=seen > 0)
        mean_r = np.divide(r_sum, seen, out=np.zeros_like(seen), where=seen > 0)
        mean_t = np.divide(t_sum, seen, out=np.zeros_like(seen), where=seen > 0)
        ok = np.isfinite(mean_r)
        reward = np.where(ok, w * mean_r + (1.0 - w) * reward, reward)
        blended = np.where(ok & (terminal < 1.0 - 1e-9), w * mean_t + (1.0 - w) * terminal,
                           terminal)
        scale = np.divide(1.0 - blended, 1.0 - terminal, out=np.ones_like(terminal),
                          where=terminal < 1.0 - 1e-9)
        prob = prob * scale[model.trans_src, model.trans_action]
        terminal = blended
    counted = seen if taken is None else np.maximum(seen, taken)
    if ee_visits > 0:
        stay = np.zeros((model.num_states, na))
        self_loop = model.trans_src == model.trans_dst
        np.add.at(stay, (model.trans_src[self_loop], model.trans_action[self_loop]),
                  model.trans_prob[self_loop])
        # As UCT's gate: the features' chance of staying, whatever the termination.
        alive = 1.0 - model.terminal
        stay = np.divide(stay, alive, out=np.zeros_like(stay), where=alive > 1e-9)
        untried = (counted < ee_visits) & (stay >= ee_noop - 1e-9)
        if ee_unsure:
            untried |= (counted < ee_visits) & unsure_reward(model.reward, snap)
        reward = np.where(untried, np.maximum(reward, ee_reward), reward)
    return TabularModel(model.states, model.known, reward, terminal, model.trans_src,
                        model.trans_action, model.trans_dst, prob), counted


# "Well inside" the range of an action's rewards: this share of its span away from both ends.
UNSURE_MARGIN = 0.1


def unsure_reward(reward: np.ndarray, snap: ForestSnapshot) -> np.ndarray:
    """(states x actions) True where the forest's expected reward lies well inside the range
    of the mean rewards the action gave where it was tried: the trees are split between
    its outcomes there."""
    unsure = np.zeros(reward.shape, dtype=bool)
    if snap.visit_rewards is None:
        return unsure
    counts = (np.ones(snap.visit_states.shape[0]) if snap.visit_counts is None
              else snap.visit_counts.astype(np.float64))
    for a in range(reward.shape[1]):
        lo, hi = int(snap.visit_start[a]), int(snap.visit_start[a + 1])
        if hi <= lo:
            continue
        mean = snap.visit_rewards[lo:hi] / counts[lo:hi]
        low, high = float(mean.min()), float(mean.max())
        margin = UNSURE_MARGIN * (high - low)
        if margin <= 0.0:
            continue
        unsure[:, a] = (reward[:, a] > low + margin) & (reward[:, a] < high - margin)
    return unsure

