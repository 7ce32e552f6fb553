"""One action's hyperparameters chosen again, spread over updates in slices of counted work.

A refit of an action's processes goes in steps: for each process in turn its hyperparameter
search (``SteppedSearch``: a step is one likelihood evaluation); then, process by process,
conditioning the action's current data on the new hyperparameters (one step) and the grid
nodes' new mean and variance (steps of a chunk of nodes). ``advance`` does steps until the
next would take its slice past ``budget`` (always at least one, so a refit always moves).
The work is counted from the points held, never timed, so a run with the same seed takes
the same steps in the same updates however loaded the machine is.

Until the refit is done the old processes keep serving. A point that arrives meanwhile is
added to them by the learner, and to the new ones here: a process already conditioned
takes it by a rank-one update of the nodes it has predicted so far; one not yet conditioned
gets it with the rest of the data when it is. The oldest point dropped likewise.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from services.learner.gp.grid_points import GridPoints
from services.learner.gp.kernels import FloatArray
from services.learner.gp.regression import GaussianProcess
from services.learner.gp.search import SteppedSearch

# The work units: one node's prediction on n points counts n^2 + NODE_PER_POINT n (the
# triangular solve, and the cross-covariance); one likelihood evaluation, or one
# factorisation, on n points counts EVALUATION_WEIGHT (n^2 + EVALUATION_FIXED). Measured
# (one BLAS thread): a node 8 us at n = 300, 1.5 us at 64; an evaluation 3.3 ms at 300,
# 0.5 ms at 64, 0.2 ms at 16 (its fixed cost: scipy's and numpy's calls).
NODE_PER_POINT = 200
EVALUATION_WEIGHT = 400
EVALUATION_FIXED = 6_000

UNLIMITED = 1 << 62  # evaluations allowed when the slice has no budget
CurrentData = Callable[[], tuple[FloatArray, FloatArray]]


def evaluation_work(points: int) -> int:
    return EVALUATION_WEIGHT * (points * points + EVALUATION_FIXED)


def node_work(points: int) -> int:
    return points * points + NODE_PER_POINT * points


class ActionRefit:
    """New hyperparameters for copies of ``processes`` (one per output) chosen on
    ``inputs`` and ``targets`` (n, outputs), then their predictions at ``nodes``."""

    def __init__(self, processes: list[GaussianProcess], inputs: FloatArray,
                 targets: FloatArray, restarts: int, nodes: GridPoints) -> None:
        self.processes = [copy.deepcopy(gp) for gp in processes]
        self.starts: list[list[FloatArray]] = []
        for i, gp in enumerate(self.processes):
            gp.hold(inputs, targets[:, i])
            self.starts.append(gp.search_starts(restarts))
        self.nodes = nodes
        self.search_points = len(inputs)  # the points the searches run on
        outputs = len(processes)
        self.mean = [np.empty(len(nodes)) for _ in range(outputs)]
        self.var = [np.empty(len(nodes)) for _ in range(outputs)]
        self.found: list[FloatArray | None] = [None] * outputs
        self.failed = [False] * outputs  # the search found nothing: the old process stays
        self.conditioned = [False] * outputs
        self.predicted = [0] * outputs  # nodes predicted, from the first
        self._searching = 0  # the process whose search is in hand (outputs: all searched)
        self._search: SteppedSearch | None = None
        self._predicting = 0  # the process conditioned or predicted next
        # What was done, for the record and for the tests: counts of steps and their work.
        self.evaluations = 0
        self.chunks = 0
        self.steps = 0  # evaluations, chunks and conditionings
        self.work = 0

    @property
    def done(self) -> bool:
        return self._predicting >= len(self.processes)

    def advance(self, budget: int, held: int, current: CurrentData) -> int:
        """Steps until the next would take this slice's work past ``budget`` (at least one;
        ``budget`` 0: to the end). ``held`` is how many points the action holds now and
        ``current`` gives them (inputs, targets), read when a process is conditioned.
        Returns the work done."""
        spent = 0
        while not self.done:
            room = budget - spent if budget > 0 else None
            if room is not None and spent > 0 and room < self._next_step_work(held):
                break
            work = self._step(room, current)
            if work > 0:
                self.steps += 1
            spent += work
        self.work += spent
        return spent

    def add_point(self, x: FloatArray, target: FloatArray) -> None:
        """A point that arrived: to the processes already conditioned."""
        for i in self._tracking():
            p = self.predicted[i]
            self.mean[i][:p], self.var[i][:p] = self.processes[i].add_point_tracking(
                x, float(target[i]), self.nodes, self.var[i][:p], count=p)

    def drop_oldest(self) -> None:
        """The oldest point went: from the processes already conditioned."""
        for i in self._tracking():
            p = self.predicted[i]
            self.mean[i][:p], self.var[i][:p] = self.processes[i].drop_oldest_tracking(
                self.nodes, self.var[i][:p], count=p)

    def close(self) -> None:
        """Stop a search in hand (its worker thread)."""
        if self._search is not None:
            self._search.close()
            self._search = None

    # -- steps -----------------------------------------------------------------------------

    def _tracking(self) -> list[int]:
        return [i for i, done in enumerate(self.conditioned) if done and not self.failed[i]]

    def _next_step_work(self, held: int) -> int:
        if self._searching < len(self.processes):
            return evaluation_work(self.processes[self._searching].num_points)
        i = self._predicting
        if self.failed[i]:
            return 0
        if not self.conditioned[i]:
            return evaluation_work(held)
        return node_work(self.processes[i].num_points)

    def _step(self, room: int | None, current: CurrentData) -> int:
        if self._searching < len(self.processes):
            return self._search_step(room)
        i = self._predicting
        gp = self.processes[i]
        if self.failed[i]:
            self._predicting += 1
            return 0
        if not self.conditioned[i]:
            inputs, targets = current()
            gp.condition_on(inputs, targets[:, i], self.found[i])
            self.conditioned[i] = True
            return evaluation_work(gp.num_points)
        per_node = node_work(gp.num_points)
        start = self.predicted[i]
        rows = len(self.nodes) - start if room is None else max(1, room // per_node)
        stop = min(len(self.nodes), start + rows)
        self.mean[i][start:stop], self.var[i][start:stop] = gp.predict_rows(
            self.nodes, start, stop)
        self.predicted[i] = stop
        self.chunks += 1
        if stop == len(self.nodes):
            self._predicting += 1
        return (stop - start) * per_node

    def _search_step(self, room: int | None) -> int:
        """Evaluations of the search in hand: as many as fit ``room`` (at least one)."""
        i = self._searching
        gp = self.processes[i]
        if self._search is None:
            self._search = SteppedSearch(gp.neg_log_marginal_likelihood, self.starts[i],
                                         gp.bounds(), gp.max_iter)
        search = self._search
        per_evaluation = evaluation_work(gp.num_points)
        allowed = UNLIMITED if room is None else max(1, room // per_evaluation)
        done = search.run(allowed)
        self.evaluations += done
        if search.finished:
            self.found[i] = search.result
            self.failed[i] = search.result is None
            self._search = None
            self._searching += 1
        return done * per_evaluation
