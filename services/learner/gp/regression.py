"""Gaussian-process regression of one scalar target over a box of inputs.

Inputs are scaled to the unit box by the bounds the process is built with, targets are
standardised (mean 0, variance 1 over the data of the last fit), and the hyperparameters
are chosen by minimising the negative log marginal likelihood with its analytic gradient
(L-BFGS-B in a box of log-hyperparameters, one deterministic start and ``restarts`` random
ones from the seed). ``add_data`` conditions on new points without choosing the
hyperparameters again (a block append to the Cholesky factor); ``add_point_tracking`` and
``drop_oldest_tracking`` also move a set of test points' posterior by a rank-one update.
A search can be run whole (``fit``) or driven one evaluation at a time by the caller
(``hold``, ``search_starts``, ``neg_log_marginal_likelihood``, then ``condition_on``).

Test points may be a plain array or a grid's nodes (``GridPoints``): with a covariance
that factors over the inputs (isotropic, ARD) the cross-covariance to a grid is built per
axis, several times faster.

The parameter vector (``params``) is ``[log v0, log b, log sigma^2, *shape]``: signal and
bias variances and noise variance in standardised target units, then the kernel's shape
parameters (``kernels``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.linalg.lapack import dpotri

from services.learner.gp.grid_points import GridPoints
from services.learner.gp.kernels import FloatArray, Kernel, make_kernel
from services.learner.gp.search import GPNumericalError, minimise

# Test points: rows of an array, or a grid's nodes.
Points = npt.ArrayLike | GridPoints

NOISE_INDEX = 2
LOG_NOISE_MAX = math.log(1.0)  # noise beyond the targets' whole variance explains nothing
START_LOG_NOISE = math.log(1e-2)
# Relative to the mean diagonal; tried in turn (tenfold steps) when the plain factor fails.
JITTER_MIN, JITTER_MAX = 1e-8, 1e-2
# Up to this size the inverse is taken by two triangular solves: multithreaded OpenBLAS's
# potri stalls for milliseconds on small matrices when the cores are busy (measured 30 ms
# for 30 x 30 on a loaded 2-core machine); beyond it potri is the faster (2x at 1,000).
SMALL_INVERSE = 150
# Rows of test points handled at once in predict: bounds the (rows x n) cross-covariance.
PREDICT_CELLS = 2_000_000


def cholesky_with_jitter(k: FloatArray) -> tuple[FloatArray, float]:
    """Lower Cholesky factor of ``k`` (+ jitter I when needed) and the jitter added: none
    first, then 1e-8 .. 1e-2 times the mean diagonal, tenfold each time."""
    if not np.all(np.isfinite(k)):
        raise GPNumericalError("the covariance matrix has non-finite entries: check the inputs "
                               "and hyperparameters for NaN or inf")
    try:
        return cholesky(k, lower=True, check_finite=False), 0.0
    except LinAlgError:
        pass
    scale = float(np.mean(np.diag(k))) if k.size else 1.0
    scale = scale if scale > 0.0 else 1.0
    relative = JITTER_MIN
    while relative <= JITTER_MAX * (1 + 1e-9):
        jitter = relative * scale
        try:
            return cholesky(k + jitter * np.eye(len(k)), lower=True, check_finite=False), jitter
        except LinAlgError:
            relative *= 10.0
    raise GPNumericalError(f"the {len(k)}x{len(k)} covariance matrix is not positive definite "
                           f"even with a jitter of {JITTER_MAX:g} times its mean diagonal "
                           f"({JITTER_MAX * scale:g}); the inputs or hyperparameters are "
                           "degenerate")


class GaussianProcess:
    """A GP over ``dim`` inputs in the box [lows, highs] (default the unit box), covariance
    ``kind`` ("isotropic", "ard" or "lowrank" of ``rank``)."""

    def __init__(self, kind: str, dim: int, lows: Sequence[float] | FloatArray | None = None,
                 highs: Sequence[float] | FloatArray | None = None, *, rank: int = 1,
                 seed: int = 0, min_noise: float = 1e-6, max_iter: int = 200,
                 min_length_scale: float | None = None) -> None:
        self.kernel: Kernel = make_kernel(kind, dim, rank)
        self.kind = kind
        self.dim = dim
        self.lows = np.zeros(dim) if lows is None else np.asarray(lows, dtype=np.float64)
        self.highs = np.ones(dim) if highs is None else np.asarray(highs, dtype=np.float64)
        if self.lows.shape != (dim,) or self.highs.shape != (dim,):
            raise ValueError(f"lows and highs must each hold {dim} bounds, got shapes "
                             f"{self.lows.shape} and {self.highs.shape}")
        if not np.all(np.isfinite(self.lows)) or not np.all(np.isfinite(self.highs)) \
                or np.any(self.highs <= self.lows):
            raise ValueError("every input needs finite bounds with high > low, got lows "
                             f"{self.lows.tolist()} and highs {self.highs.tolist()}")
        if not 0.0 < min_noise < 1.0:
            raise ValueError(f"min_noise (a share of the targets' variance) must be in (0, 1), "
                             f"got {min_noise}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {max_iter}")
        self.min_noise = min_noise
        if min_length_scale is not None and not 0.0 < min_length_scale < 1.0:
            raise ValueError(f"min_length_scale (a share of each input's range) must be in "
                             f"(0, 1), got {min_length_scale}")
        # The shortest length-scale a fit may choose (unit box): detail finer than the
        # planner's grid cannot be used, and chasing it leaves the whole grid uncertain.
        self.min_length_scale = min_length_scale
        self.max_iter = max_iter
        self._rng = np.random.default_rng(seed)
        self._params = self._start(None)
        self._x = np.empty((0, dim))  # scaled inputs
        self._y = np.empty(0)  # standardised targets
        self._y_mean = 0.0
        self._y_scale = 1.0
        self._chol = np.empty((0, 0))
        self._alpha = np.empty(0)
        self._jitter = 0.0

    # --- hyperparameters -------------------------------------------------------------
    @property
    def num_params(self) -> int:
        return self.kernel.num_params + 1

    @property
    def params(self) -> FloatArray:
        """The log-space hyperparameters ``[log v0, log b, log sigma^2, *shape]`` (a copy)."""
        return self._params.copy()

    def set_params(self, params: Sequence[float] | FloatArray) -> None:
        """Use these hyperparameters (and condition the data held on them again)."""
        self._params = self._checked(params)
        self._factor()

    def bounds(self) -> list[tuple[float, float]]:
        noise = (math.log(self.min_noise), LOG_NOISE_MAX)
        kernel = self.kernel.bounds()
        if self.min_length_scale is not None:
            # A precision a = 1 / length-scale^2 (the diagonal ones: isotropic 1, else D).
            top = -2.0 * math.log(self.min_length_scale)
            diagonal = 1 if self.kind == "isotropic" else self.dim
            for i in range(NOISE_INDEX, NOISE_INDEX + diagonal):
                low, high = kernel[i]
                kernel[i] = (min(low, top), min(high, top))
        return [*kernel[:NOISE_INDEX], noise, *kernel[NOISE_INDEX:]]

    def length_scales(self) -> FloatArray:
        """Per input dimension, the length-scale 1/sqrt(Omega_dd) in the unit box (a share of
        that input's range): large for an input the targets do not depend on."""
        return self.kernel.length_scales(self._kernel_params(self._params))

    def hyperparameters(self) -> dict[str, float | list[float] | list[list[float]]]:
        """Readable hyperparameters: variances in target units, length-scales and the
        precision matrix in the unit box."""
        scale2 = self._y_scale**2
        kernel = self._kernel_params(self._params)
        return {
            "signal_variance": float(np.exp(self._params[0])) * scale2,
            "bias_variance": float(np.exp(self._params[1])) * scale2,
            "noise_variance": float(np.exp(self._params[NOISE_INDEX])) * scale2,
            "length_scales": self.length_scales().tolist(),
            "precision": self.kernel.precision(kernel[2:]).tolist(),
        }

    # --- data ------------------------------------------------------------------------
    @property
    def num_points(self) -> int:
        return len(self._y)

    @property
    def jitter(self) -> float:
        """The jitter the last factorisation needed (0 when none), in standardised units."""
        return self._jitter

    def fit(self, x: npt.ArrayLike, y: npt.ArrayLike, restarts: int = 2,
            optimize: bool = True) -> float:
        """Hold exactly these data; choose the hyperparameters (unless ``optimize`` is
        False) from the default start and ``restarts`` random ones. Returns the negative log
        marginal likelihood of the standardised targets at the chosen hyperparameters."""
        self.hold(x, y)
        if optimize and self.num_points > 0:
            self._params = self._optimise(self.search_starts(restarts))
        self._factor()
        return self._nlml_value()

    def hold(self, x: npt.ArrayLike, y: npt.ArrayLike) -> None:
        """Hold exactly these data, the targets standardised over them, for a search driven
        by the caller (``neg_log_marginal_likelihood``); nothing is factored yet."""
        xs, ys = self._checked_data(x, y)
        self._x = self._scale(xs)
        self._set_targets(ys)

    def search_starts(self, restarts: int) -> list[FloatArray]:
        """Where ``fit`` searches from: the default start, then ``restarts`` random ones
        (drawn from this process's generator, as ``fit`` draws them)."""
        return [self._start(None)] + [self._start(self._rng) for _ in range(restarts)]

    def condition_on(self, x: npt.ArrayLike, y: npt.ArrayLike,
                     params: Sequence[float] | FloatArray | None = None) -> None:
        """Hold these data under the current standardisation of the targets (the one the
        hyperparameters were chosen in) and factor them, with ``params`` if given."""
        xs, ys = self._checked_data(x, y)
        if params is not None:
            self._params = self._checked(params)
        self._x = self._scale(xs)
        self._y = (ys - self._y_mean) / self._y_scale
        self._factor()

    def refit(self, restarts: int = 0) -> float:
        """Choose the hyperparameters again on all the data held, from the current ones (and
        ``restarts`` random starts); the targets are standardised afresh."""
        old_scale = self._y_scale
        self._set_targets(self._y * self._y_scale + self._y_mean)
        if self.num_points > 0:
            # The standardisation moved: start from the current variances in target units.
            current = self._params.copy()
            current[: NOISE_INDEX + 1] += 2.0 * math.log(old_scale / self._y_scale)
            starts = [current] + [self._start(self._rng) for _ in range(restarts)]
            self._params = self._optimise(starts)
        self._factor()
        return self._nlml_value()

    def add_data(self, x: npt.ArrayLike, y: npt.ArrayLike) -> None:
        """Condition on more points with the hyperparameters unchanged: the Cholesky factor
        grows by a block (O(n^2 m) for m new points, not O((n + m)^3))."""
        xs, ys = self._checked_data(x, y)
        if len(ys) == 0:
            return
        if self.num_points == 0:
            self._x = self._scale(xs)
            self._set_targets(ys)
            self._factor()
            return
        new_x = self._scale(xs)
        new_y = (ys - self._y_mean) / self._y_scale
        kernel = self._kernel_params(self._params)
        diagonal = float(np.exp(self._params[NOISE_INDEX])) + self._jitter
        cross = self.kernel.covariance(kernel, self._x, new_x)
        corner = self.kernel.covariance(kernel, new_x, new_x) + diagonal * np.eye(len(ys))
        self._x = np.vstack([self._x, new_x])
        self._y = np.concatenate([self._y, new_y])
        below = solve_triangular(self._chol, cross, lower=True, check_finite=False)
        try:
            corner_chol = cholesky(corner - below.T @ below, lower=True, check_finite=False)
        except LinAlgError:
            self._factor()  # the appended block is not positive definite: jitter it all
            return
        n, m = len(self._chol), len(ys)
        chol = np.zeros((n + m, n + m))
        chol[:n, :n] = self._chol
        chol[n:, :n] = below.T
        chol[n:, n:] = corner_chol
        self._chol = chol
        self._alpha = cho_solve((chol, True), self._y, check_finite=False)

    def add_point_tracking(self, x: npt.ArrayLike, y: float, points: Points,
                           variance: FloatArray, count: int | None = None
                           ) -> tuple[FloatArray, FloatArray]:
        """``add_data`` of one point, returning the new posterior mean and variance (target
        units, latent) at ``points`` (their first ``count`` only, if given) given their
        ``variance`` before it: the variance drops by cov(p, x)^2 / (var(x) + noise) with
        the hyperparameters fixed, so the update costs one cross-covariance, O(m n), not the
        O(m n^2) of ``predict``."""
        xs = self._checked_points(np.asarray(x, dtype=np.float64).reshape(1, -1))
        pts = self._test_points(points)
        rows = len(pts) if count is None else count
        scale2 = self._y_scale**2
        kernel = self._kernel_params(self._params)
        new = self._scale(xs)
        if self.num_points == 0:
            self.add_data(xs, [y])
            return self._predicted_rows(pts, 0, rows)
        diagonal = float(np.exp(self._params[NOISE_INDEX])) + self._jitter
        to_new = self.kernel.covariance(kernel, self._x, new)[:, 0]
        u = cho_solve((self._chol, True), to_new, check_finite=False)
        var_new = float(self.kernel.covariance(kernel, new, new)[0, 0] - to_new @ u)
        jitter = self._jitter
        self.add_data(xs, [y])
        if self._jitter != jitter:  # refactored with more jitter: the update no longer holds
            return self._predicted_rows(pts, 0, rows)
        # One pass over the (m, n + 1) cross-covariance gives the mean and cov(p, x).
        weights = np.stack([self._alpha, np.append(-u, 1.0)], axis=1)
        products = self._cross_products(kernel, pts, 0, rows, weights)
        mean, cov = products[:, 0], products[:, 1]
        var = np.maximum(np.asarray(variance, dtype=np.float64) / scale2
                         - cov**2 / max(var_new + diagonal, 1e-300), 0.0)
        return mean * self._y_scale + self._y_mean, var * scale2

    def drop_oldest_tracking(self, points: Points, variance: FloatArray,
                             count: int | None = None) -> tuple[FloatArray, FloatArray]:
        """Forget the oldest point held (hyperparameters and standardisation kept), returning
        the posterior mean and variance at ``points`` (the first ``count``) given their
        ``variance`` before: with A = (K + sigma^2 I)^-1, leaving point j out raises the
        variance at p by (A k_p)_j^2 / A_jj, one cross-covariance, O(m n)."""
        pts = self._test_points(points)
        rows = len(pts) if count is None else count
        if self.num_points <= 1:
            self._x, self._y = self._x[:0], self._y[:0]
            self._factor()
            return self._predicted_rows(pts, 0, rows)
        scale2 = self._y_scale**2
        kernel = self._kernel_params(self._params)
        first = np.zeros(self.num_points)
        first[0] = 1.0
        column = cho_solve((self._chol, True), first, check_finite=False)  # A e_0
        jitter, held = self._jitter, self._x
        self._x, self._y = self._x[1:], self._y[1:]
        self._factor(keep_jitter=True)
        if self._jitter != jitter:  # needed more jitter: the update no longer holds
            return self._predicted_rows(pts, 0, rows)
        # One pass over the cross-covariance to all n points, the one dropped included.
        weights = np.stack([column, np.insert(self._alpha, 0, 0.0)], axis=1)
        products = self._cross_products(kernel, pts, 0, rows, weights, held)
        var = (np.asarray(variance, dtype=np.float64) / scale2
               + products[:, 0] ** 2 / max(float(column[0]), 1e-300))
        return products[:, 1] * self._y_scale + self._y_mean, var * scale2

    def normalised(self, variance: FloatArray) -> FloatArray:
        """A latent variance (target units) as :meth:`uncertainty` reports it, in [0, 1]."""
        return np.clip(np.asarray(variance) / (self._y_scale**2 * float(np.exp(self._params[0]))),
                       0.0, 1.0)

    # --- predictions -----------------------------------------------------------------
    def predict(self, x: Points, return_var: bool = True, include_noise: bool = False
                ) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and variance (of the latent function; with the observation noise
        if ``include_noise``) at the rows of x, in target units. Without ``return_var`` the
        variance is an empty array (the mean alone costs O(n) per point, the variance O(n^2)).
        """
        points = self._test_points(x)
        mean, var = self._predict_standardised(points, return_var, 0, len(points))
        mean = mean * self._y_scale + self._y_mean
        if not return_var:
            return mean, np.empty(0)
        if include_noise:
            var = var + float(np.exp(self._params[NOISE_INDEX]))
        return mean, var * self._y_scale**2

    def predict_rows(self, x: Points, start: int, stop: int) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and latent variance (target units) at rows [start, stop) of x: a
        node chunk of a prediction spread over several updates."""
        return self._predicted_rows(self._test_points(x), start, stop)

    def _predicted_rows(self, points: FloatArray | GridPoints, start: int, stop: int
                        ) -> tuple[FloatArray, FloatArray]:
        mean, var = self._predict_standardised(points, True, start, stop)
        return mean * self._y_scale + self._y_mean, var * self._y_scale**2

    def uncertainty(self, x: npt.ArrayLike) -> FloatArray:
        """How unknown the target is at the rows of x, in [0, 1]: the posterior variance of
        the latent function over the prior variance v0 of its correlated part, clipped. With
        no data (or far from it) this is 1; at a training point with small noise it is ~0.
        The constant part b is left out of the denominator because any data pin it down: with
        it, far from the data the ratio would settle at v0 / (v0 + b) instead of 1."""
        points = self._test_points(x)
        _, var = self._predict_standardised(points, True, 0, len(points))
        return np.clip(var / float(np.exp(self._params[0])), 0.0, 1.0)

    # --- the objective ---------------------------------------------------------------
    def neg_log_marginal_likelihood(self, params: Sequence[float] | FloatArray
                                    ) -> tuple[float, FloatArray]:
        """-log p(y | X, params) of the held (scaled, standardised) data and its gradient in
        the log-space ``params``."""
        theta = self._checked(params)
        n = self.num_points
        if n == 0:
            return 0.0, np.zeros(self.num_params)
        kernel = self._kernel_params(theta)
        noise = float(np.exp(theta[NOISE_INDEX]))
        correlated = self.kernel.correlated_part(kernel, self._x)
        k = correlated + float(np.exp(kernel[1])) + noise * np.eye(n)
        chol, _ = cholesky_with_jitter(k)
        alpha = cho_solve((chol, True), self._y, check_finite=False)
        value = (0.5 * float(self._y @ alpha) + float(np.sum(np.log(np.diag(chol))))
                 + 0.5 * n * math.log(2.0 * math.pi))
        # dNLML/dK = 1/2 (K^-1 - alpha alpha^T)
        inverse = cholesky_inverse(chol)
        d_k = 0.5 * (inverse - np.outer(alpha, alpha))
        grad_kernel = self.kernel.gradient(kernel, self._x, correlated, d_k)
        grad_noise = noise * float(np.trace(d_k))
        grad = np.insert(grad_kernel, NOISE_INDEX, grad_noise)
        return value, grad

    # --- internals -------------------------------------------------------------------
    def _optimise(self, starts: list[FloatArray]) -> FloatArray:
        try:
            return minimise(self.neg_log_marginal_likelihood, starts, self.bounds(),
                            self.max_iter)
        except GPNumericalError as error:
            raise GPNumericalError(f"on {self.num_points} points: {error}") from error

    def _factor(self, keep_jitter: bool = False) -> None:
        """Factor K + sigma^2 I of the held data at the current hyperparameters (with
        ``keep_jitter``, first with the jitter the last factor had: a principal submatrix
        of a positive definite matrix is one too)."""
        if self.num_points == 0:
            self._chol, self._alpha, self._jitter = np.empty((0, 0)), np.empty(0), 0.0
            return
        kernel = self._kernel_params(self._params)
        noise = float(np.exp(self._params[NOISE_INDEX]))
        k = self.kernel.covariance(kernel, self._x, self._x) + noise * np.eye(self.num_points)
        if keep_jitter and self._jitter > 0.0:
            try:
                self._chol = cholesky(k + self._jitter * np.eye(self.num_points), lower=True,
                                      check_finite=False)
            except LinAlgError:
                self._chol, self._jitter = cholesky_with_jitter(k)
        else:
            self._chol, self._jitter = cholesky_with_jitter(k)
        self._alpha = cho_solve((self._chol, True), self._y, check_finite=False)

    def _nlml_value(self) -> float:
        if self.num_points == 0:
            return 0.0
        return (0.5 * float(self._y @ self._alpha) + float(np.sum(np.log(np.diag(self._chol))))
                + 0.5 * self.num_points * math.log(2.0 * math.pi))

    def _predict_standardised(self, points: FloatArray | GridPoints, return_var: bool,
                              start: int, stop: int) -> tuple[FloatArray, FloatArray]:
        """At rows [start, stop) of the (scaled) points."""
        kernel = self._kernel_params(self._params)
        prior = self.kernel.prior_variance(kernel)
        m, n = stop - start, self.num_points
        if n == 0:
            return np.zeros(m), np.full(m, prior)
        mean = np.empty(m)
        var = np.empty(m if return_var else 0)
        rows = max(1, PREDICT_CELLS // n)
        for first in range(0, m, rows):
            block = slice(first, min(m, first + rows))
            cross = self._cross(kernel, points, start + first, start + block.stop)
            mean[block] = cross @ self._alpha
            if return_var:
                solved = solve_triangular(self._chol, cross.T, lower=True, check_finite=False)
                var[block] = np.maximum(prior - np.einsum("ij,ij->j", solved, solved), 0.0)
        return mean, var

    def _test_points(self, x: Points) -> FloatArray | GridPoints:
        """Scaled rows, or a grid of the same inputs (scaled as it is used)."""
        if isinstance(x, GridPoints):
            if x.dim != self.dim:
                raise ValueError(f"a grid over {x.dim} inputs for a GP over {self.dim}")
            return x
        return self._scale(self._checked_points(x))

    def _cross(self, kernel: FloatArray, points: FloatArray | GridPoints, start: int,
               stop: int) -> FloatArray:
        """k(points[start:stop], held inputs): per axis on a grid when the kernel factors."""
        block = self._grid_correlated(kernel, points, start, stop, self._x)
        if block is None:
            return self.kernel.covariance(kernel, self._rows(points, start, stop), self._x)
        block += np.exp(kernel[1])
        return block

    def _cross_products(self, kernel: FloatArray, points: FloatArray | GridPoints,
                        start: int, stop: int, weights: FloatArray,
                        inputs: FloatArray | None = None) -> FloatArray:
        """k(points[start:stop], inputs) @ weights (inputs: those held), the constant b
        added through the weights' sums rather than to every entry."""
        held = self._x if inputs is None else inputs
        block = self._grid_correlated(kernel, points, start, stop, held)
        if block is None:
            return np.asarray(self.kernel.covariance(kernel, self._rows(points, start, stop),
                                                     held) @ weights, dtype=np.float64)
        return np.asarray(block @ weights + np.exp(kernel[1]) * weights.sum(axis=0),
                          dtype=np.float64)

    def _rows(self, points: FloatArray | GridPoints, start: int, stop: int) -> FloatArray:
        if isinstance(points, GridPoints):
            return self._scale(points.values[start:stop])
        return points[start:stop]

    def _grid_correlated(self, kernel: FloatArray, points: FloatArray | GridPoints,
                         start: int, stop: int, inputs: FloatArray) -> FloatArray | None:
        """The correlated part of k(points[start:stop], inputs) built per axis, when the
        points are a grid and the kernel factors over the inputs; else None."""
        if not isinstance(points, GridPoints):
            return None
        first, last, offset = points.leading_span(start, stop)
        span = self.highs - self.lows
        axes = [(points.axes[0][first:last] - self.lows[0]) / span[0],
                *[(axis - low) / width for axis, low, width
                  in zip(points.axes[1:], self.lows[1:], span[1:], strict=True)]]
        block = self.kernel.grid_correlated(kernel, axes, inputs)
        if block is None or (start == offset and stop - offset == len(block)):
            return block
        return block[start - offset: stop - offset]

    def _start(self, rng: np.random.Generator | None) -> FloatArray:
        kernel = self.kernel.start(rng)
        log_noise = START_LOG_NOISE if rng is None else rng.uniform(math.log(1e-5),
                                                                   math.log(1e-1))
        return np.insert(kernel, NOISE_INDEX, max(log_noise, math.log(self.min_noise)))

    def _kernel_params(self, params: FloatArray) -> FloatArray:
        return np.delete(params, NOISE_INDEX)

    def _set_targets(self, y: FloatArray) -> None:
        self._y_mean = float(np.mean(y)) if len(y) else 0.0
        spread = float(np.std(y)) if len(y) > 1 else 0.0
        # Constant targets keep unit scale: dividing by ~0 would blow up the noise floor.
        self._y_scale = spread if spread > 1e-12 * max(1.0, abs(self._y_mean)) else 1.0
        self._y = (y - self._y_mean) / self._y_scale

    def _scale(self, x: FloatArray) -> FloatArray:
        return (x - self.lows) / (self.highs - self.lows)

    def _checked(self, params: Sequence[float] | FloatArray) -> FloatArray:
        theta = np.asarray(params, dtype=np.float64)
        if theta.shape != (self.num_params,):
            raise ValueError(f"a {self.kind} GP over {self.dim} inputs takes {self.num_params} "
                             f"parameters, got shape {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise ValueError(f"hyperparameters must be finite, got {theta.tolist()}")
        return theta

    def _checked_points(self, x: npt.ArrayLike) -> FloatArray:
        points = np.asarray(x, dtype=np.float64)
        if points.ndim == 1 and self.dim == 1:
            points = points[:, None]
        if points.ndim != 2 or points.shape[1] != self.dim:
            raise ValueError(f"inputs must be an (n, {self.dim}) array, got shape {points.shape}")
        if not np.all(np.isfinite(points)):
            raise ValueError("inputs must be finite")
        return points

    def _checked_data(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        points = self._checked_points(x)
        targets = np.asarray(y, dtype=np.float64).ravel()
        if len(targets) != len(points):
            raise ValueError(f"{len(points)} inputs but {len(targets)} targets")
        if not np.all(np.isfinite(targets)):
            raise ValueError("targets must be finite")
        return points, targets


def cholesky_inverse(chol: FloatArray) -> FloatArray:
    """(L L^T)^-1 from the lower factor L (LAPACK potri fills one triangle; mirrored)."""
    if len(chol) <= SMALL_INVERSE:
        return np.asarray(cho_solve((chol, True), np.eye(len(chol)), check_finite=False),
                          dtype=np.float64)
    inverse, info = dpotri(chol, lower=1)
    if info != 0:
        raise GPNumericalError(f"inverting the factored covariance failed (LAPACK info {info})")
    lower = np.tril(inverse)
    return np.asarray(lower + np.tril(lower, -1).T, dtype=np.float64)
