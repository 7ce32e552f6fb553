"""Gaussian-process regression for GP-RMAX's model (pure numpy + scipy, no bus): covariance
variants with analytic gradients (``kernels``), the regression itself (``regression``), the
hyperparameter search whole or one evaluation at a time (``search``), and a refit spread
over updates (``refit``)."""

from services.learner.gp.grid_points import GridPoints
from services.learner.gp.kernels import KINDS, Kernel, make_kernel
from services.learner.gp.regression import GaussianProcess, GPNumericalError, cholesky_with_jitter
from services.learner.gp.search import SteppedSearch, minimise

__all__ = ["KINDS", "GPNumericalError", "GaussianProcess", "GridPoints", "Kernel",
           "SteppedSearch", "cholesky_with_jitter", "make_kernel", "minimise"]
