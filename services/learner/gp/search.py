"""The hyperparameter search, whole or a counted number of likelihood evaluations at a time.

``minimise`` is L-BFGS-B (scipy) from each start in turn, the best result winning.
``SteppedSearch`` runs the same ``minimise`` as a coroutine on a worker thread: its objective
counts the evaluations it is allowed, and when they are spent it reports back and blocks
until the caller allows more (``run``). The caller waits while the worker runs, so the
work happens inside the caller's update, never beside it; and since L-BFGS-B's steps
depend only on the values it computes, the evaluations, and the result, are those of an
uninterrupted ``minimise`` whatever the timing. scipy's L-BFGS-B cannot be paused between
evaluations through its public API; the thread is how it is paused here, rather than a
second implementation of a bounded quasi-Newton search. The worker evaluates the
objective itself (on data nobody else touches meanwhile), so an update costs two thread
hand-overs however many evaluations it allows: a hand-over per evaluation was measured at
0.1 ms median but 1 to 2 ms on the loaded 2-core machine.

The worker holds its two queues and the objective, never the search object, so dropping
the search, or the learner holding it, stops the worker: a finaliser tells it to raise
inside its objective, which unwinds ``minimize``, and the thread ends. It is a daemon as
well, so that nothing left waiting can keep the interpreter from exiting.
"""

from __future__ import annotations

import queue
import threading
import weakref
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import minimize

from services.learner.gp.kernels import FloatArray

Objective = Callable[[FloatArray], tuple[float, FloatArray]]
STOP_WAIT_S = 5.0  # how long closing waits for the worker to unwind (it takes microseconds)
STOP = -1  # the allowance that stops the worker


class GPNumericalError(RuntimeError):
    """The covariance matrix could not be factored (not finite, or not positive definite
    even with the largest jitter)."""


class _Stopped(Exception):
    """Raised inside the worker's objective to unwind a search nobody waits for."""


def minimise(objective: Objective, starts: Sequence[FloatArray],
             bounds: list[tuple[float, float]], max_iter: int) -> FloatArray:
    """L-BFGS-B from each start (clipped into the bounds); the lowest finite value wins. A
    start whose evaluations fail numerically is passed over; all failing raises."""
    lower = np.array([b[0] for b in bounds])
    upper = np.array([b[1] for b in bounds])
    best: tuple[float, FloatArray] | None = None
    failures: list[str] = []
    for start in starts:
        try:
            result = minimize(objective, np.clip(start, lower, upper), jac=True,
                              method="L-BFGS-B", bounds=bounds, options={"maxiter": max_iter})
        except GPNumericalError as error:
            failures.append(str(error))
            continue
        value = float(result.fun)
        if np.isfinite(value) and (best is None or value < best[0]):
            best = (value, np.asarray(result.x, dtype=np.float64))
    if best is None:
        raise GPNumericalError(f"no hyperparameter search of {len(starts)} succeeded: "
                               f"{'; '.join(failures)}")
    return best[1]


class SteppedSearch:
    """``minimise(objective, starts, ...)`` advanced by :meth:`run`, a few evaluations at a
    time."""

    def __init__(self, objective: Objective, starts: Sequence[FloatArray],
                 bounds: list[tuple[float, float]], max_iter: int) -> None:
        self._grants: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._reports: queue.SimpleQueue[tuple[str, object, int]] = queue.SimpleQueue()
        worker = threading.Thread(
            target=_work, args=(self._grants, self._reports, objective,
                                [s.copy() for s in starts], bounds, max_iter),
            name="gp-hyperparameter-search", daemon=True)
        worker.start()
        self._finalizer = weakref.finalize(self, _stop, self._grants, worker)
        self.evaluations = 0
        self.finished = False
        self.result: FloatArray | None = None  # the best, once finished (None: all failed)
        self.error = ""  # why, when it finished without a result

    def run(self, evaluations: int) -> int:
        """Let the search do up to ``evaluations`` more (at least one) and wait for them;
        returns how many it did, fewer when it finished."""
        if self.finished:
            return 0
        self._grants.put(max(1, evaluations))
        kind, payload, done = self._reports.get()
        self.evaluations += done
        if kind != "paused":
            self.finished = True
            self._finalizer.detach()  # the worker has ended
            if kind == "result":
                self.result = np.asarray(payload, dtype=np.float64)
            else:
                self.error = str(payload)
        return done

    def close(self) -> None:
        """Stop the worker (it is stopped anyway when the search is dropped)."""
        self._finalizer()


def _work(grants: queue.SimpleQueue[int], reports: queue.SimpleQueue[tuple[str, object, int]],
          objective: Objective, starts: list[FloatArray], bounds: list[tuple[float, float]],
          max_iter: int) -> None:
    allowed, done = 0, 0

    def metered(params: FloatArray) -> tuple[float, FloatArray]:
        nonlocal allowed, done
        if allowed == 0:
            reports.put(("paused", None, done))
            allowed, done = grants.get(), 0
            if allowed == STOP:
                raise _Stopped
        allowed -= 1
        done += 1
        return objective(params)

    allowed = grants.get()
    if allowed == STOP:
        return
    try:
        reports.put(("result", minimise(metered, starts, bounds, max_iter), done))
    except _Stopped:
        return
    except Exception as error:  # noqa: BLE001 - reported to the caller, who must not hang
        reports.put(("error", f"{type(error).__name__}: {error}", done))


def _stop(grants: queue.SimpleQueue[int], worker: threading.Thread) -> None:
    grants.put(STOP)
    if worker is not threading.current_thread():
        worker.join(STOP_WAIT_S)
