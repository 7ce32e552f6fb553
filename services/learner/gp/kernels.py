"""Covariance functions for the Gaussian processes, with analytic gradients.

Every variant is k(x, x') = v0 exp(-q/2) + b with q = (x - x')^T Omega (x - x'); they differ
in the precision matrix Omega:

- "isotropic": Omega = h I (one length-scale for every input);
- "ard": Omega = diag(a) (one length-scale per input, automatic relevance determination);
- "lowrank": Omega = M M^T + diag(a), M of shape (D, r) (relevant directions need not be
  axis-aligned).

A kernel's parameter vector is ``[log v0, log b, *shape]``, where ``shape`` is ``[log h]``,
``[log a_1 .. log a_D]`` or ``[log a_1 .. log a_D, M entries row-major]``; the logs keep the
positive quantities positive under an unconstrained (or box-bounded) optimiser, the entries
of M are free. Inputs are expected in the unit box (the regression scales them).

The gradient is returned contracted: given G = dL/dK for some scalar L of the covariance
matrix, ``gradient`` returns dL/dtheta, which costs O(n^2 D) instead of materialising one
n x n derivative matrix per parameter.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import cdist

FloatArray = npt.NDArray[np.float64]

# The box (in log space) the hyperparameter search stays in; inputs live in [0, 1] and
# targets are standardised, so these are generous. Length-scale 1/sqrt(a): 0.01 .. 100 boxes.
LOG_PRECISION_BOUNDS = (np.log(1e-4), np.log(1e4))
LOG_SIGNAL_BOUNDS = (np.log(1e-4), np.log(1e2))
LOG_BIAS_BOUNDS = (np.log(1e-6), np.log(1e1))
MIX_BOUNDS = (-100.0, 100.0)  # entries of M: |M| = 100 is a precision of 1e4, as a's bound

# Where the first (deterministic) search starts: signal of the targets' variance, a bias
# a tenth of it, length-scale a third of the box.
START_LOG_SIGNAL = 0.0
START_LOG_BIAS = float(np.log(0.1))
START_LOG_PRECISION = float(np.log(1.0 / 0.3**2))


class Kernel(ABC):
    """One covariance variant over ``dim`` inputs (see the module's docstring)."""

    kind: ClassVar[str]

    def __init__(self, dim: int) -> None:
        if dim < 1:
            raise ValueError(f"a kernel needs at least one input dimension, got dim={dim}")
        self.dim = dim

    # --- the shape of Omega: subclasses -----------------------------------------------
    @property
    @abstractmethod
    def num_shape_params(self) -> int:
        """How many parameters define Omega."""

    @abstractmethod
    def features(self, shape: FloatArray, x: FloatArray) -> FloatArray:
        """Rows z with |z_i - z_j|^2 = (x_i - x_j)^T Omega (x_i - x_j) (Omega = F^T F)."""

    @abstractmethod
    def precision(self, shape: FloatArray) -> FloatArray:
        """Omega, (D, D)."""

    @abstractmethod
    def pull_back(self, shape: FloatArray, d_omega: FloatArray) -> FloatArray:
        """dL/dshape from dL/dOmega (symmetric, (D, D)) by the chain rule."""

    @abstractmethod
    def shape_bounds(self) -> list[tuple[float, float]]:
        """The search box of the shape parameters."""

    @abstractmethod
    def shape_start(self, rng: np.random.Generator | None) -> FloatArray:
        """The default start (``rng`` None) or a random one drawn from ``rng``."""

    # --- shared by all variants ------------------------------------------------------
    @property
    def num_params(self) -> int:
        return 2 + self.num_shape_params

    def bounds(self) -> list[tuple[float, float]]:
        return [LOG_SIGNAL_BOUNDS, LOG_BIAS_BOUNDS, *self.shape_bounds()]

    def start(self, rng: np.random.Generator | None = None) -> FloatArray:
        """A parameter vector to start a search from: the default one without ``rng``."""
        if rng is None:
            head = [START_LOG_SIGNAL, START_LOG_BIAS]
        else:
            head = [rng.uniform(np.log(0.1), np.log(10.0)), rng.uniform(np.log(1e-3), 0.0)]
        return np.concatenate([head, self.shape_start(rng)])

    def check(self, theta: FloatArray) -> None:
        if theta.shape != (self.num_params,):
            raise ValueError(f"{self.kind} kernel over {self.dim} inputs takes "
                             f"{self.num_params} parameters, got shape {theta.shape}")

    def covariance(self, theta: FloatArray, x1: FloatArray, x2: FloatArray) -> FloatArray:
        """k(x1_i, x2_j), (len(x1), len(x2))."""
        self.check(theta)
        shape = theta[2:]
        q = cdist(self.features(shape, x1), self.features(shape, x2), "sqeuclidean")
        # In place: at (grid nodes x points) sizes the temporaries cost more than the exp.
        q *= -0.5
        np.exp(q, out=q)
        q *= np.exp(theta[0])
        q += np.exp(theta[1])
        return q

    def axis_precisions(self, shape: FloatArray) -> FloatArray | None:
        """Omega's diagonal when Omega is diagonal (the covariance then factors into one
        term per input), else None."""
        return None

    def grid_correlated(self, theta: FloatArray, axes: Sequence[FloatArray], x2: FloatArray
                        ) -> FloatArray | None:
        """v0 exp(-q/2) (the covariance without its constant b) between every node of the
        grid axes[0] x axes[1] x ... (C order: the last axis fastest) and the rows of x2, or
        None when Omega is not diagonal. With a diagonal Omega, exp(-q/2) is a product of one
        factor per input, each taken over that axis's few values: the (N, n) result costs
        N n products, not N n D differences and N n exps (5 to 7 times faster on a 10^4
        grid)."""
        self.check(theta)
        precisions = self.axis_precisions(theta[2:])
        if precisions is None:
            return None
        n = len(x2)
        out: FloatArray | None = None
        for d, axis in enumerate(axes):
            factor = np.exp(-0.5 * precisions[d] * (axis[:, None] - x2[None, :, d]) ** 2)
            if out is None:
                out = factor * np.exp(theta[0])  # v0 on the smallest table
            else:
                out = (out[:, None, :] * factor[None, :, :]).reshape(-1, n)
        assert out is not None
        return out

    def correlated_part(self, theta: FloatArray, x: FloatArray) -> FloatArray:
        """v0 exp(-q/2) over the rows of x (the covariance without its constant b)."""
        self.check(theta)
        z = self.features(theta[2:], x)
        return np.exp(theta[0]) * np.exp(-0.5 * cdist(z, z, "sqeuclidean"))

    def prior_variance(self, theta: FloatArray) -> float:
        """k(x, x) = v0 + b, the same at every x."""
        return float(np.exp(theta[0]) + np.exp(theta[1]))

    def gradient(self, theta: FloatArray, x: FloatArray, correlated: FloatArray,
                 d_k: FloatArray) -> FloatArray:
        """dL/dtheta given d_k = dL/dK (symmetric, n x n) for K = covariance(theta, x, x)
        and ``correlated`` = correlated_part(theta, x)."""
        self.check(theta)
        weighted = d_k * correlated  # H_ij = G_ij v0 exp(-q_ij / 2)
        d_log_signal = float(weighted.sum())
        d_log_bias = float(np.exp(theta[1]) * d_k.sum())
        # dK_ij = -1/2 H_ij d(q_ij), q_ij = D_ij^T Omega D_ij with D_ij = x_i - x_j, so
        # dL/dOmega = -1/2 sum_ij H_ij D_ij D_ij^T = -(X^T diag(H 1) X - X^T H X) for
        # symmetric H: O(n^2 D) with no per-pair outer products.
        row_sums = weighted.sum(axis=1)
        d_omega = -((x * row_sums[:, None]).T @ x - x.T @ (weighted @ x))
        d_omega = 0.5 * (d_omega + d_omega.T)
        return np.concatenate([[d_log_signal, d_log_bias], self.pull_back(theta[2:], d_omega)])

    def length_scales(self, theta: FloatArray) -> FloatArray:
        """Per input, 1/sqrt(Omega_dd): how far along that axis alone the correlation falls
        to exp(-1/2) (in the units of the inputs handed over, the unit box)."""
        self.check(theta)
        return np.asarray(1.0 / np.sqrt(np.diag(self.precision(theta[2:]))), dtype=np.float64)


class IsotropicKernel(Kernel):
    """Omega = h I; shape = [log h]."""

    kind = "isotropic"

    @property
    def num_shape_params(self) -> int:
        return 1

    def features(self, shape: FloatArray, x: FloatArray) -> FloatArray:
        return np.asarray(x * np.sqrt(np.exp(shape[0])), dtype=np.float64)

    def precision(self, shape: FloatArray) -> FloatArray:
        return np.exp(shape[0]) * np.eye(self.dim)

    def axis_precisions(self, shape: FloatArray) -> FloatArray | None:
        return np.full(self.dim, np.exp(shape[0]))

    def pull_back(self, shape: FloatArray, d_omega: FloatArray) -> FloatArray:
        return np.array([np.exp(shape[0]) * np.trace(d_omega)])

    def shape_bounds(self) -> list[tuple[float, float]]:
        return [LOG_PRECISION_BOUNDS]

    def shape_start(self, rng: np.random.Generator | None) -> FloatArray:
        return np.array([START_LOG_PRECISION if rng is None else random_log_precision(rng)])


class ArdKernel(Kernel):
    """Omega = diag(a); shape = [log a_1 .. log a_D]."""

    kind = "ard"

    @property
    def num_shape_params(self) -> int:
        return self.dim

    def features(self, shape: FloatArray, x: FloatArray) -> FloatArray:
        return np.asarray(x * np.sqrt(np.exp(shape)), dtype=np.float64)

    def precision(self, shape: FloatArray) -> FloatArray:
        return np.diag(np.exp(shape))

    def axis_precisions(self, shape: FloatArray) -> FloatArray | None:
        return np.asarray(np.exp(shape), dtype=np.float64)

    def pull_back(self, shape: FloatArray, d_omega: FloatArray) -> FloatArray:
        return np.asarray(np.exp(shape) * np.diag(d_omega), dtype=np.float64)

    def shape_bounds(self) -> list[tuple[float, float]]:
        return [LOG_PRECISION_BOUNDS] * self.dim

    def shape_start(self, rng: np.random.Generator | None) -> FloatArray:
        if rng is None:
            return np.full(self.dim, START_LOG_PRECISION)
        return np.array([random_log_precision(rng) for _ in range(self.dim)])


class LowRankKernel(Kernel):
    """Omega = M M^T + diag(a), M (D, rank); shape = [log a_1 .. log a_D, M row-major]."""

    kind = "lowrank"

    def __init__(self, dim: int, rank: int = 1) -> None:
        super().__init__(dim)
        if not 1 <= rank <= dim:
            raise ValueError(f"the lowrank kernel's rank must be in 1..{dim} (the inputs), "
                             f"got rank={rank}")
        self.rank = rank

    @property
    def num_shape_params(self) -> int:
        return self.dim + self.dim * self.rank

    def split(self, shape: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(a, M) from the shape vector."""
        return np.exp(shape[: self.dim]), shape[self.dim:].reshape(self.dim, self.rank)

    def features(self, shape: FloatArray, x: FloatArray) -> FloatArray:
        # (x_i - x_j)^T (M M^T + diag a)(x_i - x_j) = |M^T D_ij|^2 + |sqrt(a) * D_ij|^2
        a, mix = self.split(shape)
        return np.hstack([x @ mix, x * np.sqrt(a)])

    def precision(self, shape: FloatArray) -> FloatArray:
        a, mix = self.split(shape)
        return np.asarray(mix @ mix.T + np.diag(a), dtype=np.float64)

    def pull_back(self, shape: FloatArray, d_omega: FloatArray) -> FloatArray:
        a, mix = self.split(shape)
        d_mix = 2.0 * d_omega @ mix  # d(M M^T) pulled back through a symmetric dL/dOmega
        return np.concatenate([a * np.diag(d_omega), d_mix.ravel()])

    def shape_bounds(self) -> list[tuple[float, float]]:
        return [LOG_PRECISION_BOUNDS] * self.dim + [MIX_BOUNDS] * (self.dim * self.rank)

    def shape_start(self, rng: np.random.Generator | None) -> FloatArray:
        # M = 0 is a stationary point of any objective in M (the gradient 2 G M vanishes),
        # so even the default start gives M small non-zero entries (fixed ones, no rng).
        if rng is None:
            diag = np.full(self.dim, START_LOG_PRECISION)
            mix = 0.5 * np.cos(np.arange(self.dim * self.rank) + 1.0)
        else:
            diag = np.array([random_log_precision(rng) for _ in range(self.dim)])
            mix = rng.normal(0.0, 1.0, self.dim * self.rank)
        return np.concatenate([diag, mix])


def random_log_precision(rng: np.random.Generator) -> float:
    """log a for a length-scale drawn log-uniformly in 0.05 .. 1 box widths."""
    return float(-2.0 * rng.uniform(np.log(0.05), np.log(1.0)))


KINDS: tuple[str, ...] = ("isotropic", "ard", "lowrank")


def make_kernel(kind: str, dim: int, rank: int = 1) -> Kernel:
    """The kernel named ``kind`` ("isotropic", "ard" or "lowrank") over ``dim`` inputs."""
    if kind == "isotropic":
        return IsotropicKernel(dim)
    if kind == "ard":
        return ArdKernel(dim)
    if kind == "lowrank":
        return LowRankKernel(dim, rank)
    raise ValueError(f"unknown covariance kind {kind!r}; choose one of {', '.join(KINDS)}")
