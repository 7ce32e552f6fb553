"""Gaussian-process regression: kernel and likelihood gradients, interpolation, ARD
relevance, the normalised uncertainty, jitter, incremental conditioning, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.gp import (
    KINDS,
    GaussianProcess,
    GPNumericalError,
    cholesky_with_jitter,
    make_kernel,
)


def central_differences(f, theta: np.ndarray, step: float = 1e-6) -> np.ndarray:
    grad = np.empty_like(theta)
    for i in range(len(theta)):
        e = np.zeros_like(theta)
        e[i] = step
        grad[i] = (f(theta + e) - f(theta - e)) / (2 * step)
    return grad


@pytest.mark.parametrize("kind", KINDS)
def test_kernel_gradient_matches_finite_differences(kind: str) -> None:
    rng = np.random.default_rng(3)
    kernel = make_kernel(kind, 3, rank=2)
    x = rng.uniform(size=(12, 3))
    theta = kernel.start(rng)
    weights = rng.normal(size=(12, 12))
    weights = weights + weights.T  # any symmetric dL/dK

    def loss(t: np.ndarray) -> float:
        return float(np.sum(weights * kernel.covariance(t, x, x)))

    analytic = kernel.gradient(theta, x, kernel.correlated_part(theta, x), weights)
    numeric = central_differences(loss, theta)
    assert analytic.shape == (kernel.num_params,)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_likelihood_gradient_matches_finite_differences(kind: str) -> None:
    rng = np.random.default_rng(4)
    gp = GaussianProcess(kind, 3, lows=[-1, 0, 2], highs=[1, 5, 3], rank=2, seed=0)
    x = rng.uniform([-1, 0, 2], [1, 5, 3], size=(25, 3))
    gp.fit(x, np.sin(3 * x[:, 0]) + 0.1 * x[:, 1] ** 2, optimize=False)
    theta = gp.params + rng.normal(0.0, 0.3, gp.num_params)  # away from the start

    value, analytic = gp.neg_log_marginal_likelihood(theta)
    numeric = central_differences(lambda t: gp.neg_log_marginal_likelihood(t)[0], theta)
    assert np.isfinite(value)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6)


def test_likelihood_of_a_hand_computed_case() -> None:
    # Two points 0 and 1, ARD a = 1, v0 = 1, b = e^-30 (~0), noise e^-2: K = [[1+n, e^-1/2],
    # [e^-1/2, 1+n]]; targets +-1 after standardisation (mean 0.5, std 0.5 of 0 and 1).
    gp = GaussianProcess("ard", 1)
    gp.set_params([0.0, -30.0, -2.0, 0.0])
    gp.fit([[0.0], [1.0]], [0.0, 1.0], optimize=False)
    noise, cross = np.exp(-2.0), np.exp(-0.5)
    k = np.array([[1 + noise, cross], [cross, 1 + noise]]) + np.exp(-30.0)
    y = np.array([-1.0, 1.0])
    expected = (0.5 * y @ np.linalg.solve(k, y) + 0.5 * np.log(np.linalg.det(k))
                + np.log(2 * np.pi))
    assert gp.neg_log_marginal_likelihood(gp.params)[0] == pytest.approx(expected, rel=1e-12)


def test_predictions_interpolate_a_smooth_function() -> None:
    x = np.linspace(0.0, 2 * np.pi, 15)
    gp = GaussianProcess("ard", 1, lows=[0.0], highs=[2 * np.pi], seed=0)
    gp.fit(x[:, None], np.sin(x))
    grid = np.linspace(0.0, 2 * np.pi, 400)
    mean, var = gp.predict(grid[:, None])
    assert np.max(np.abs(mean - np.sin(grid))) < 5e-3
    assert var.shape == (400,) and np.all(var >= 0.0)
    alone, empty = gp.predict(grid[:, None], return_var=False)
    np.testing.assert_allclose(alone, mean)
    assert empty.size == 0


def test_ard_finds_the_irrelevant_input() -> None:
    # 20 points, the target depends on x0 only. The lines probed run past the data so that
    # the uncertainty has something to vary along x0 (it rises beyond the data).
    rng = np.random.default_rng(7)
    x = np.column_stack([rng.uniform(0.0, 0.6, 20), rng.uniform(0.0, 1.0, 20)])
    gp = GaussianProcess("ard", 2, seed=0)
    gp.fit(x, np.sin(6 * x[:, 0]))
    scales = gp.length_scales()
    assert scales[1] > 10 * scales[0]

    line = np.linspace(-0.5, 1.5, 81)
    spread_along_x1 = max(np.ptp(gp.uncertainty(np.column_stack([np.full(81, x0), line])))
                          for x0 in (0.1, 0.3, 0.5, 0.8))
    spread_along_x0 = min(np.ptp(gp.uncertainty(np.column_stack([line, np.full(81, x1)])))
                          for x1 in (0.1, 0.5, 0.9))
    assert spread_along_x0 > 0.5
    assert spread_along_x1 < 0.05 * spread_along_x0


def test_lowrank_finds_an_oblique_direction() -> None:
    # The target varies along x0 + x1 only: Omega's leading eigenvector is ~(1, 1)/sqrt(2).
    rng = np.random.default_rng(8)
    x = rng.uniform(size=(30, 2))
    gp = GaussianProcess("lowrank", 2, rank=1, seed=0)
    gp.fit(x, np.sin(3 * (x[:, 0] + x[:, 1])))
    eigenvalues, eigenvectors = np.linalg.eigh(np.array(gp.hyperparameters()["precision"]))
    leading = eigenvectors[:, -1]
    assert abs(leading @ np.array([1.0, 1.0]) / np.sqrt(2)) > 0.99
    assert eigenvalues[-1] > 10 * eigenvalues[0]


@pytest.mark.parametrize("kind", KINDS)
def test_no_data_means_full_uncertainty(kind: str) -> None:
    gp = GaussianProcess(kind, 2, lows=[-5, -5], highs=[5, 5], rank=1)
    points = np.random.default_rng(0).uniform(-8, 8, size=(30, 2))
    np.testing.assert_array_equal(gp.uncertainty(points), np.ones(30))
    mean, var = gp.predict(points)
    np.testing.assert_array_equal(mean, np.zeros(30))
    assert np.all(var > 0)


def test_uncertainty_small_at_training_points_and_full_far_away() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(15, 2))
    gp = GaussianProcess("ard", 2, seed=0)
    gp.fit(x, np.cos(2 * x[:, 0]) * x[:, 1])
    assert np.all(gp.uncertainty(x) < 0.05)
    assert np.all(gp.uncertainty(np.array([[50.0, 50.0], [-40.0, 3.0]])) == 1.0)


def test_jitter_factors_a_singular_matrix() -> None:
    k = np.ones((4, 4))  # rank one: the plain factorisation fails
    chol, jitter = cholesky_with_jitter(k)
    assert 0.0 < jitter <= 1e-2
    np.testing.assert_allclose(chol @ chol.T, k + jitter * np.eye(4), atol=1e-12)
    assert cholesky_with_jitter(np.eye(3))[1] == 0.0
    with pytest.raises(GPNumericalError, match="not positive definite"):
        cholesky_with_jitter(-np.eye(3))
    with pytest.raises(GPNumericalError, match="non-finite"):
        cholesky_with_jitter(np.array([[1.0, np.nan], [np.nan, 1.0]]))


def test_duplicated_inputs_take_the_jitter_path() -> None:
    x = np.repeat(np.linspace(0.0, 1.0, 6), 3)[:, None]  # every input three times
    gp = GaussianProcess("ard", 1, min_noise=1e-12)
    gp.set_params([0.0, np.log(0.1), -690.0, np.log(10.0)])  # noise e^-690: none
    gp.fit(x, np.sin(3 * x[:, 0]), optimize=False)
    assert gp.jitter > 0.0
    mean, _ = gp.predict(x)
    np.testing.assert_allclose(mean, np.sin(3 * x[:, 0]), atol=1e-3)
    gp.fit(x, np.sin(3 * x[:, 0]))  # the search copes with them too
    assert np.max(np.abs(gp.predict(x)[0] - np.sin(3 * x[:, 0]))) < 1e-2


def test_fit_is_deterministic_given_the_seed() -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(size=(20, 2))
    y = np.sin(4 * x[:, 0]) + x[:, 1]
    first, second = GaussianProcess("lowrank", 2, seed=5), GaussianProcess("lowrank", 2, seed=5)
    assert first.fit(x, y, restarts=2) == second.fit(x, y, restarts=2)
    np.testing.assert_array_equal(first.params, second.params)
    grid = rng.uniform(size=(10, 2))
    np.testing.assert_array_equal(first.predict(grid)[0], second.predict(grid)[0])


def test_add_data_matches_a_full_factorisation() -> None:
    rng = np.random.default_rng(6)
    x = rng.uniform(size=(40, 2))
    y = np.sin(3 * x[:, 0]) * np.cos(2 * x[:, 1])
    gp = GaussianProcess("ard", 2, seed=0)
    gp.fit(x[:20], y[:20])
    params = gp.params
    gp.add_data(x[20:30], y[20:30])  # a block
    for i in range(30, 40):
        gp.add_data(x[i:i + 1], y[i:i + 1])  # rank one
    assert gp.num_points == 40
    np.testing.assert_array_equal(gp.params, params)  # not re-optimised
    grid = rng.uniform(size=(50, 2))
    incremental = gp.predict(grid)
    gp.set_params(params)  # factors all 40 points from scratch
    full = gp.predict(grid)
    np.testing.assert_allclose(incremental[0], full[0], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(incremental[1], full[1], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(gp.predict(x[20:])[0], y[20:], atol=0.05)


def test_refit_chooses_hyperparameters_for_the_data_added() -> None:
    # Three points say little about the length-scale; after 30 more, refitting predicts better
    # than conditioning on them with the first hyperparameters.
    rng = np.random.default_rng(9)
    x = rng.uniform(size=(33, 1))
    y = np.sin(8 * x[:, 0])
    gp = GaussianProcess("ard", 1, seed=0)
    gp.fit(x[:3], y[:3])
    gp.add_data(x[3:], y[3:])
    grid = np.linspace(0, 1, 200)[:, None]
    before = np.max(np.abs(gp.predict(grid)[0] - np.sin(8 * grid[:, 0])))
    gp.refit()
    after = np.max(np.abs(gp.predict(grid)[0] - np.sin(8 * grid[:, 0])))
    assert after < 0.5 * before


def test_constructor_and_inputs_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown covariance kind"):
        GaussianProcess("matern", 2)
    with pytest.raises(ValueError, match="rank"):
        GaussianProcess("lowrank", 2, rank=3)
    with pytest.raises(ValueError, match="high > low"):
        GaussianProcess("ard", 2, lows=[0, 1], highs=[1, 1])
    gp = GaussianProcess("ard", 2)
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        gp.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="3 inputs but 2 targets"):
        gp.fit(np.zeros((3, 2)), [1.0, 2.0])
    with pytest.raises(ValueError, match="takes 5 parameters"):
        gp.set_params([0.0, 0.0])


def test_tracked_add_matches_a_fresh_prediction() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, (25, 2))
    gp = GaussianProcess("ard", 2, seed=2)
    gp.fit(x, np.sin(3 * x[:, 0]) + x[:, 1])
    points = rng.uniform(0, 1, (150, 2))
    _, var = gp.predict(points)
    for _ in range(8):
        new = rng.uniform(0, 1, 2)
        mean, var = gp.add_point_tracking(new, float(np.sin(3 * new[0]) + new[1]), points, var)
    fresh_mean, fresh_var = gp.predict(points)
    assert np.allclose(mean, fresh_mean, atol=1e-10)
    assert np.allclose(var, fresh_var, atol=1e-10)
    assert np.allclose(gp.normalised(var), gp.uncertainty(points), atol=1e-10)


def test_a_fit_keeps_to_the_shortest_length_scale_allowed() -> None:
    # A step (a wall) pulls the length-scale along x toward zero; the bound holds it.
    x = np.linspace(0, 1, 40)[:, None] * np.ones((1, 2))
    x[:, 1] = np.random.default_rng(0).uniform(0, 1, 40)
    y = np.where(x[:, 0] < 0.5, 0.0, 1.0)
    free = GaussianProcess("ard", 2, seed=1)
    free.fit(x, y)
    bounded = GaussianProcess("ard", 2, seed=1, min_length_scale=0.3)
    bounded.fit(x, y)
    assert free.length_scales()[0] < 0.2
    assert bounded.length_scales()[0] >= 0.3 - 1e-9
    with pytest.raises(ValueError, match="min_length_scale"):
        GaussianProcess("ard", 2, min_length_scale=1.5)
