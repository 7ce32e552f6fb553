"""Gaussian-process regression for GP-RMAX's model (pure numpy + scipy, no bus): covariance
variants with analytic gradients (``kernels``) and the regression itself (``regression``)."""

from services.learner.gp.kernels import KINDS, Kernel, make_kernel
from services.learner.gp.regression import GaussianProcess, GPNumericalError, cholesky_with_jitter

__all__ = ["KINDS", "GPNumericalError", "GaussianProcess", "Kernel", "cholesky_with_jitter",
           "make_kernel"]
