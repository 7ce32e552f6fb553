"""GP-RMAX's model learner (Jung & Stone 2010): one Gaussian process per (state variable,
action), written out on the planner's grid.

Each process regresses one feature's change over one action's experiences (the prior mean
is then "nothing moves", which is what an unexplored pair should predict) with a
covariance chosen by ``kernel``: isotropic, ARD (one length-scale per input, so an input
the change does not depend on gets a long one and stops making the model uncertain) or
low rank plus diagonal. The model published is the processes' predictions at every grid
node: the mean next state, and the uncertainty c in [0, 1] where the planner blends toward
V_MAX (``exploration``): the processes' normalised posterior variance (the largest over the
features), a grid cell's visit count (known after ``known_count`` visits), or none.

The reward and the end: an env that declares them (``reward_model`` in its description)
has them evaluated at the predicted next state; otherwise they are learned by the same
machinery (one process each per action, over the state).

Cost. A prediction at N nodes costs O(N n^2) for n training points; between hyperparameter
fits one added point moves the nodes' mean and variance in O(N n) (a rank-one update of the
posterior). Each action keeps at most ``max_points`` (beyond, the oldest goes) and an
experience the processes already predict (error within ``skip_error`` of the feature's
range and uncertainty below ``skip_uncertainty``) is not added; hyperparameters are
chosen again when an action's points reach 8, 16, 32, ... and every ``refit_every`` points
after that. Only the experienced action's predictions are recomputed; dropping the oldest
point moves them by a rank-one update too.

A refit (the searches, then the nodes' predictions afresh, O(N n^2)) would take up to a
second and more: it is spread over the updates (``gp.refit.ActionRefit``), each experience
absorbed doing a slice of at most ``refit_work`` counted units of it, while the old
hyperparameters keep serving. Refits asked for wait their turn, one action at a time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from services.learner.gp.grid_points import GridPoints
from services.learner.gp.kernels import FloatArray
from services.learner.gp.refit import ActionRefit
from services.learner.gp.regression import GaussianProcess
from shared.description import EnvSpec
from shared.grid import Grid
from shared.options import option
from shared.snapshots.grid_model import GridModel
from shared.transition import Transition

# Default node budget per state dimension count: a 2-D task gets 50 x 50 (49 x 49 centred);
# beyond, 14,641 nodes: 11^4 in 4-D for a goal task (9^4 and 10^4 left Acrobot's resting arm
# off a node, stuck there), 10^4 for an avoidance task (Grid.for_spec says why).
DEFAULT_NODES_2D = 2_500
DEFAULT_NODES = 14_641
FIRST_REFIT = 8  # hyperparameters chosen at 8, 16, 32, ... points
REFITS_KEPT = 100  # the record of the last refits finished (``finished_refits``)


@dataclass(frozen=True)
class RefitRecord:
    """One refit's work: how it was spread over the updates."""

    serial: int  # the refits started before it, plus one
    action: int
    points: int  # the points its searches were run on
    slices: int  # the updates that did some of it
    evaluations: int
    chunks: int
    work: int  # in ``refit_work`` units
    kept: int  # processes whose search failed, the old hyperparameters kept


@dataclass(frozen=True)
class GPOptions:
    """GP-RMAX's learner (learner.options)."""

    kernel: Literal["isotropic", "ard", "lowrank"] = option(
        "ard", "covariance: one length-scale (isotropic), one per input (ard), or low rank "
               "plus diagonal (lowrank)")
    rank: int = option(1, "lowrank: the rank of the correlated part", ge=1)
    exploration: Literal["auto", "gp", "grid", "none"] = option(
        "auto", "where the planner is optimistic: the processes' variance (gp), grid cells "
                "visited fewer than known_count times (grid), nowhere (none); auto: gp, "
                "but none where the env declares a reward under which every step that "
                "does not end the episode earns the most (an avoidance task)")
    known_uncertainty: float = option(0.1, "gp exploration: an uncertainty at or below this "
                                           "is known (0); above, rescaled to [0, 1]",
                                      ge=0, lt=1)
    known_count: int = option(1, "grid exploration: visits of a cell and action that make "
                                 "it known", ge=1)
    grid_nodes: int | None = option(None, "the planning grid's node budget (auto: 2,500 "
                                          "for 2 features or fewer, else 14,641)", ge=2)
    max_points: int = option(300, "training points kept per action (the oldest go first)",
                             ge=4)
    refit_every: int = option(100, "hyperparameters chosen again after this many new points "
                                   "(and at 8, 16, 32, ... before)", ge=1)
    min_length_scale: float = option(0.1, "the shortest length-scale a fit may choose, as a "
                                          "share of each feature's range", gt=0, lt=1)
    restarts: int = option(1, "random restarts of each hyperparameter fit", ge=0)
    refit_work: int = option(
        40_000_000, "the most of a refit one absorbed experience does (counted, not timed: a "
                    "likelihood evaluation on n points counts 400 (n^2 + 6,000), a node's "
                    "prediction n^2 + 200 n; at least one step); 0: the whole refit at once",
        ge=0)
    skip_error: float = option(0.01, "an experience predicted within this share of each "
                                     "feature's range (and certain) is not added", ge=0)
    skip_uncertainty: float = option(0.05, "the uncertainty below which a well-predicted "
                                           "experience is not added", ge=0, le=1)


def chosen_exploration(spec: EnvSpec, asked: str, avoidance: bool) -> str:
    """``asked``, with auto resolved from the env's description: none for an avoidance
    task (:func:`is_avoidance_task`), else gp."""
    if asked != "auto":
        return asked
    return "none" if avoidance else "gp"


def is_avoidance_task(spec: EnvSpec, nodes: FloatArray) -> bool:
    """True when the env declares its reward and, at every grid node and action, a step
    that does not end the episode earns ``reward_max`` (balance, do not fall).

    There optimism misleads: R-Max's value of an unknown pair, V_MAX, is the value of
    never failing, so every uncertain pair looks as good as perfect balance, and whenever
    the model's own estimate of balancing falls short of perfect (it always does, a little)
    the agent leaves what it can do for what it does not know, and falls. Measured on the
    bicycle (3 seeds, episodes 11-20): 85 steps balanced with gp exploration, 935 without.
    Where reward_max comes only with the end of the episode (a goal: Mountain Car,
    Acrobot), optimism is what finds the goal: Acrobot without it settled at rest on both
    seeds measured. An env without a declared reward gets gp (the published method)."""
    model = spec.reward_model
    if model is None:
        return False
    for a in range(spec.num_actions):
        acts = np.full(len(nodes), a)
        reward, p_end = model.evaluate(nodes, acts, nodes)
        going_on = np.asarray(p_end) < 1.0
        if np.any(np.asarray(reward)[going_on] < spec.reward_max):
            return False
    return True


class GPModelLearner:
    """GP-RMAX's learner behind the learner service's interface: its model goes to the grid
    value-iteration planner."""

    name = "gp"
    model_kind: ClassVar[str] = "grid"
    Options: ClassVar[type] = GPOptions

    def __init__(self, spec: EnvSpec, options: GPOptions, seed: int = 0) -> None:
        self.check_env(spec, options)
        self.spec = spec
        self.options = options
        budget = options.grid_nodes or (DEFAULT_NODES_2D if spec.dim <= 2 else DEFAULT_NODES)
        # A goal task's grid gets a node at the middle of each range (its rest state
        # usually), an avoidance task's not (the balance it keeps is unstable): Grid.for_spec.
        avoidance = is_avoidance_task(spec, Grid.for_spec(spec, budget, centred=False).nodes())
        self.grid = Grid.for_spec(spec, budget, centred=not avoidance)
        self.exploration = chosen_exploration(spec, options.exploration, avoidance)
        self.node_points = GridPoints.from_axes(self.grid.axes())
        self.nodes = self.node_points.values
        self.lows = np.array([f.min for f in spec.features], dtype=np.float64)
        self.highs = np.array([f.max for f in spec.features], dtype=np.float64)
        self.span = np.where(self.highs > self.lows, self.highs - self.lows, 1.0)
        na, d = spec.num_actions, spec.dim
        self.learn_reward = spec.reward_model is None
        # Per action: the state features' processes, then (without a declared reward) the
        # reward's and the end's.
        outputs = d + (2 if self.learn_reward else 0)
        box_lo = np.where(self.highs > self.lows, self.lows, self.lows - 0.5)
        box_hi = np.where(self.highs > self.lows, self.highs, self.highs + 0.5)
        # A fit chasing a discontinuity (Mountain Car's wall) with a very short length-scale
        # leaves most of the grid uncertain, optimistic forever; nor can the planner use
        # detail finer than its grid's cells.
        shortest = options.min_length_scale
        self.processes = [[GaussianProcess(options.kernel, d, box_lo, box_hi,
                                           rank=min(options.rank, d),
                                           seed=seed * 1_000 + a * 37 + i,
                                           min_length_scale=shortest)
                           for i in range(outputs)] for a in range(na)]
        # Each process's posterior mean and variance at the nodes (None: to predict afresh).
        self.node_mean: list[list[np.ndarray | None]] = [[None] * outputs for _ in range(na)]
        self.node_var: list[list[np.ndarray | None]] = [[None] * outputs for _ in range(na)]
        self.inputs: list[list[np.ndarray]] = [[] for _ in range(na)]
        self.targets: list[list[np.ndarray]] = [[] for _ in range(na)]
        self._next_refit = [FIRST_REFIT] * na
        self._added = [0] * na
        self.cell_counts = np.zeros((self.grid.size, na), dtype=np.int64)
        n = self.grid.size
        self.next_states = np.repeat(self.nodes[:, None, :], na, axis=1)
        self.reward = np.full((n, na), float(spec.reward_max))
        self.terminal = np.zeros((n, na))
        self.gp_uncertainty = np.ones((n, na))
        self.experiences = 0
        self.skipped = 0
        self.refits = 0  # asked for
        self.refits_done = 0
        self._refit_queue: deque[int] = deque()  # actions waiting for a refit
        self._refit: ActionRefit | None = None
        self._refit_action = -1
        self._refit_slices = 0
        self.last_slice_work = 0  # the refit work the last experience absorbed did
        self.finished_refits: deque[RefitRecord] = deque(maxlen=REFITS_KEPT)
        self._stale: set[int] = set(range(na))
        self._refresh()
        # The grid's cell lookup is compiled (numba) on first use, a third of a second:
        # here, not in the first experience's update.
        self._nearest_node(self.nodes[0])

    @staticmethod
    def check_env(spec: EnvSpec, options: GPOptions) -> None:
        """A GP over a feature needs a range to scale it by."""
        for f in spec.features:
            if not (math.isfinite(f.min) and math.isfinite(f.max)):
                raise ValueError(f"feature {f.name!r} has no finite range; the grid and the "
                                 "Gaussian processes need one for every feature")

    # -- learning --------------------------------------------------------------------------

    def absorb(self, batch: list[Transition]) -> bool:
        for t in batch:
            self._add(t)
            self._advance_refit()
        changed = bool(self._stale)
        self._refresh()
        return changed

    @property
    def refitting(self) -> ActionRefit | None:
        """The refit in hand, if any (its action: ``refitting_action``)."""
        return self._refit

    @property
    def refitting_action(self) -> int | None:
        return None if self._refit is None else self._refit_action

    def close(self) -> None:
        """Stop a refit in hand (its search's worker thread; dropping the learner does too)."""
        if self._refit is not None:
            self._refit.close()
            self._refit = None

    def _add(self, t: Transition) -> None:
        a = int(t.a)
        x = np.asarray(t.s, dtype=np.float64)
        y = np.asarray(t.s2, dtype=np.float64)
        self.experiences += 1
        node = self._nearest_node(x)
        if self.cell_counts[node, a] < self.options.known_count:
            self._stale.add(a)  # grid exploration's uncertainty changes there
        self.cell_counts[node, a] += 1
        target = np.clip(y, self.lows, self.highs) - x
        if self.learn_reward:
            target = np.concatenate([target, [float(t.r), 1.0 if t.terminal else 0.0]])
        if self._predicted(a, x, target):
            self.skipped += 1
            return
        self.inputs[a].append(x)
        self.targets[a].append(target)
        dropped = len(self.inputs[a]) > self.options.max_points
        if dropped:
            del self.inputs[a][0], self.targets[a][0]
        # Counted in points added, not held: once the window is full the held count stays
        # at max_points, and the hyperparameters would never be chosen again.
        self._added[a] += 1
        count = self._added[a]
        if count >= self._next_refit[a]:
            self._next_refit[a] = (count * 2 if count * 2 <= self.options.refit_every
                                   else count + self.options.refit_every)
            self.refits += 1
            if a not in self._refit_queue:
                self._refit_queue.append(a)
        for i, gp in enumerate(self.processes[a]):
            # The hyperparameters stay: the nodes' mean and variance follow the one point
            # (and the oldest dropped) in O(N n) rather than a new O(N n^2) prediction.
            before = self.node_var[a][i]
            mean, var = gp.add_point_tracking(x, float(target[i]), self.node_points,
                                              np.empty(0) if before is None else before)
            if dropped:
                mean, var = gp.drop_oldest_tracking(self.node_points, var)
            self.node_mean[a][i], self.node_var[a][i] = mean, var
        if self._refit is not None and self._refit_action == a:
            self._refit.add_point(x, target)
            if dropped:
                self._refit.drop_oldest()
        self._stale.add(a)

    def _advance_refit(self) -> None:
        """One slice of the refit in hand (or of the next one waiting)."""
        self.last_slice_work = 0
        if self._refit is None:
            if not self._refit_queue:
                return
            a = self._refit_queue.popleft()
            self._refit = ActionRefit(self.processes[a], np.array(self.inputs[a]),
                                      np.array(self.targets[a]), self.options.restarts,
                                      self.node_points)
            self._refit_action, self._refit_slices = a, 0
        job, a = self._refit, self._refit_action
        self.last_slice_work = job.advance(self.options.refit_work, len(self.inputs[a]),
                                           lambda: self._data(a))
        self._refit_slices += 1
        if job.done:
            self._swap_in(a, job)

    def _data(self, a: int) -> tuple[FloatArray, FloatArray]:
        return np.array(self.inputs[a]), np.array(self.targets[a])

    def _swap_in(self, a: int, job: ActionRefit) -> None:
        """The refit's processes and their node predictions replace the old ones."""
        for i, new in enumerate(job.processes):
            if not job.failed[i]:
                self.processes[a][i] = new
                self.node_mean[a][i], self.node_var[a][i] = job.mean[i], job.var[i]
        self.refits_done += 1
        self.finished_refits.append(RefitRecord(
            serial=self.refits_done, action=a, points=job.search_points,
            slices=self._refit_slices, evaluations=job.evaluations, chunks=job.chunks,
            work=job.work, kept=sum(job.failed)))
        job.close()
        self._refit = None
        self._stale.add(a)

    def _predicted(self, a: int, x: np.ndarray, target: np.ndarray) -> bool:
        """True when action ``a``'s processes already predict this experience, certainly."""
        if len(self.inputs[a]) < FIRST_REFIT:
            return False
        scale = np.concatenate([self.span, [self._reward_span(), 1.0]]) \
            if self.learn_reward else self.span
        for i, gp in enumerate(self.processes[a]):
            mean, _ = gp.predict(x[None, :], return_var=False)
            if abs(float(mean[0]) - float(target[i])) > self.options.skip_error * scale[i]:
                return False
            if float(gp.uncertainty(x[None, :])[0]) > self.options.skip_uncertainty:
                return False
        return True

    def _reward_span(self) -> float:
        span = float(self.spec.reward_max - self.spec.reward_min)
        return span if span > 0 else 1.0

    def _nearest_node(self, x: np.ndarray) -> int:
        idx, w = self.grid.corners(x)
        return int(idx[0, int(np.argmax(w[0]))])

    # -- the model on the grid ------------------------------------------------------------

    def _refresh(self) -> None:
        d = self.spec.dim
        for a in sorted(self._stale):
            gps = self.processes[a]
            if gps[0].num_points == 0:
                continue  # the prior: nothing moves, everything uncertain
            for i, gp in enumerate(gps):
                if self.node_var[a][i] is None:
                    self.node_mean[a][i], self.node_var[a][i] = gp.predict(self.node_points)
            mean = [m for m in self.node_mean[a] if m is not None]
            var = [v for v in self.node_var[a] if v is not None]
            change = np.stack(mean[:d], axis=1)
            self.next_states[:, a, :] = np.clip(self.nodes + change, self.lows, self.highs)
            self.gp_uncertainty[:, a] = np.max(
                np.stack([gp.normalised(v) for gp, v in zip(gps, var, strict=True)], axis=1),
                axis=1)
            if self.learn_reward:
                self.reward[:, a] = np.clip(mean[d], self.spec.reward_min, self.spec.reward_max)
                self.terminal[:, a] = np.clip(mean[d + 1], 0.0, 1.0)
        if not self.learn_reward:
            # Only the experienced actions' predicted next states moved.
            model = self.spec.reward_model
            assert model is not None
            for a in sorted(self._stale):
                acts = np.full(self.grid.size, a)
                r, p_end = model.evaluate(self.nodes, acts, self.next_states[:, a, :])
                self.reward[:, a] = np.asarray(r, dtype=np.float64)
                self.terminal[:, a] = np.clip(np.asarray(p_end, dtype=np.float64), 0, 1)
        self._stale.clear()

    def uncertainty(self) -> np.ndarray:
        """(N, A) in [0, 1]: how unknown each node's pair is, by ``exploration``."""
        kind = self.exploration
        if kind == "none":
            return np.zeros_like(self.gp_uncertainty)
        if kind == "grid":
            return (self.cell_counts < self.options.known_count).astype(np.float64)
        # Below known_uncertainty a pair is known (R-Max's "known"): the processes' residual
        # variance there, blended toward V_MAX at every step, would shorten the planner's
        # horizon to about 1 / c steps (measured: 20 on Mountain Car, too short to plan the
        # swing, and three seeds of five rocked in the valley at the step cap).
        floor = self.options.known_uncertainty
        return np.clip((self.gp_uncertainty - floor) / (1.0 - floor), 0.0, 1.0)

    def snapshot(self) -> dict[str, Any]:
        return GridModel(self.grid, self.next_states, self.reward, self.terminal,
                         self.uncertainty()).to_dict()

    def length_scales(self, action: int) -> np.ndarray:
        """(outputs, D) each process's per-input length-scale (a share of the input's range),
        for the ARD figure."""
        return np.stack([gp.length_scales() for gp in self.processes[action]])
