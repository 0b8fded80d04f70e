"""The sparse belief (planners.sparse_gp) against the FITC equations written out densely here
(Quinonero-Candela & Rasmussen 2005, eqs. 24-25), against the exact GP where the inducing grid
holds every reading, and against its own sequential conditioning."""

from __future__ import annotations

import numpy as np
import pytest

from planners.gp import GPHyperparameters, GPPosterior, Standardisation
from planners.sparse_gp import (FIT_READINGS, JITTER, SparseGPPosterior, fit_readings, fit_sparse_gp, inducing_grid,
                                inducing_side_allowed)

from test_gp import ref_kernel, ref_normalise

DOMAIN = np.array([[0.0, 20.0], [-5.0, 15.0]])
HYPER = GPHyperparameters((0.23, 0.31), 0.02, 0.4)


def random_data(rng, n):
    x = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(n, 2))
    return x, 3.0 + 2.0 * np.sin(x[:, 0] / 3.0) * np.cos(x[:, 1] / 4.0) + 0.1 * rng.normal(size=n)


def ref_fitc(x, y, xs, side, hyper, stdz):
    """FITC's predictive mean and latent variance, dense and unwhitened:
    ``Sigma = (K_uu + K_uf Lambda^-1 K_fu)^-1``, ``mean = c + K_*u Sigma K_uf Lambda^-1 (z - c)``,
    ``var = k_** - Q_** + K_*u Sigma K_u*``, ``Lambda = diag(K_ff - Q_ff) + s2 I``."""
    g = np.linspace(0.0, 1.0, side)
    gx, gy = np.meshgrid(g, g)
    z_in = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    u, us = ref_normalise(x, DOMAIN), ref_normalise(xs, DOMAIN)
    ls, c = hyper.lengthscales, hyper.constant_mean
    kuu = ref_kernel(z_in, z_in, ls) + JITTER * np.eye(len(z_in))
    kuf, kus = ref_kernel(z_in, u, ls), ref_kernel(z_in, us, ls)
    kuu_inv = np.linalg.inv(kuu)
    lam = 1.0 - np.einsum("mi,mk,ki->i", kuf, kuu_inv, kuf) + hyper.noise_variance
    sigma = np.linalg.inv(kuu + (kuf / lam) @ kuf.T)
    targets = (y - stdz.mean) / stdz.std
    mean = c + kus.T @ sigma @ (kuf @ ((targets - c) / lam))
    var = 1.0 - np.einsum("mi,mk,ki->i", kus, kuu_inv, kus) + np.einsum("mi,mk,ki->i", kus, sigma, kus)
    return mean * stdz.std + stdz.mean, var * stdz.std**2


def test_predictions_match_the_dense_fitc_equations():
    rng = np.random.default_rng(0)
    x, y = random_data(rng, 60)
    stdz = Standardisation.of(y)
    post = SparseGPPosterior.from_data(DOMAIN, x, y, HYPER, stdz, inducing_points=36)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(25, 2))
    mean, var = post.predict(xs)
    ref_mean, ref_var = ref_fitc(x, y, xs, 6, HYPER, stdz)
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-7)
    np.testing.assert_allclose(var, ref_var, rtol=0, atol=1e-7)


def test_with_every_reading_on_the_inducing_grid_it_is_the_exact_posterior():
    """Readings on grid nodes leave no residual: the readings then see the field only through
    u, so FITC's posterior is the exact one (up to the jitter)."""
    rng = np.random.default_rng(1)
    grid = inducing_grid(49)  # 7 x 7
    nodes = grid[rng.choice(len(grid), 30, replace=False)]
    x = DOMAIN[:, 0] + nodes * (DOMAIN[:, 1] - DOMAIN[:, 0])
    y = np.sin(x[:, 0] / 3.0) + 0.1 * rng.normal(size=30)
    stdz = Standardisation.of(y)
    hyper = GPHyperparameters((0.3, 0.4), 0.05, -0.2)
    sparse = SparseGPPosterior.from_data(DOMAIN, x, y, hyper, stdz, inducing_points=49)
    exact = GPPosterior.from_data(DOMAIN, x, y, hyper, stdz)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(40, 2))
    for got, want in zip(sparse.predict(xs), exact.predict(xs)):
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-4)


def test_fantasy_path_moments_match_sequential_conditioning_on_fantasised_means():
    rng = np.random.default_rng(2)
    x, y = random_data(rng, 40)
    post = SparseGPPosterior.from_data(DOMAIN, x, y, HYPER, inducing_points=64)
    paths = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(6, 3, 2))
    paths[0, 1] = paths[0, 0] + 0.3  # strongly correlated consecutive via-points
    means, variances = post.fantasy_path_moments(paths)
    for p, path in enumerate(paths):
        belief = post
        for i, via in enumerate(path):
            mean, var = belief.predict(via[None])
            assert means[p, i] == pytest.approx(mean[0], abs=1e-9)
            assert variances[p, i] == pytest.approx(var[0], abs=1e-9)
            belief = belief.condition(via[None], mean)


def test_condition_equals_from_data_and_leaves_the_original_unchanged():
    rng = np.random.default_rng(3)
    x, y = random_data(rng, 30)
    stdz = Standardisation.of(y[:20])
    first = SparseGPPosterior.from_data(DOMAIN, x[:20], y[:20], HYPER, stdz, inducing_points=25)
    before = first.predict(x[20:])
    both = first.condition(x[20:], y[20:])
    direct = SparseGPPosterior.from_data(DOMAIN, x, y, HYPER, stdz, inducing_points=25)
    for got, want in zip(both.predict(x[:5]), direct.predict(x[:5])):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    assert both.num_observations == 30 and first.num_observations == 20
    for got, want in zip(first.predict(x[20:]), before):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError):
        first.precision[0, 0] = 1.0


def test_far_from_every_reading_it_reverts_to_the_prior():
    rng = np.random.default_rng(4)
    x, y = random_data(rng, 20)
    post = SparseGPPosterior.from_data(DOMAIN, x, y, GPHyperparameters((0.05, 0.05), 0.02, 0.7), inducing_points=100)
    mean, var = post.predict(np.array([[200.0, 300.0]]))
    assert mean[0] == pytest.approx(post.prior_mean, abs=1e-12)
    assert var[0] == pytest.approx(post.standardisation.std**2, rel=1e-12)


def test_the_fit_uses_evenly_spaced_readings_and_the_sparse_posterior_holds_all():
    assert list(fit_readings(7)) == list(range(7))
    chosen = fit_readings(2000)
    assert len(chosen) == FIT_READINGS and chosen[0] == 0 and chosen[-1] == 1999
    assert np.all(np.diff(chosen) >= 3) and np.all(np.diff(chosen) <= 5)
    rng = np.random.default_rng(5)
    x, y = random_data(rng, 40)
    fit = fit_sparse_gp(DOMAIN, x, y, inducing_points=49)
    assert isinstance(fit.posterior, SparseGPPosterior)
    assert fit.posterior.num_observations == 40 and fit.posterior.num_inducing == 49
    # 40 readings are all in the fit: the hyperparameters are the exact MAP fit's
    from planners.gp_fit import fit_gp

    exact = fit_gp(DOMAIN, x, y)
    assert fit.posterior.hyperparameters == exact.posterior.hyperparameters and fit.loss == exact.loss


def test_the_inducing_grid_is_a_square_grid_over_the_unit_square():
    grid = inducing_grid(9)
    assert sorted(map(tuple, grid.round(12))) == [(a, b) for a in (0.0, 0.5, 1.0) for b in (0.0, 0.5, 1.0)]
    with pytest.raises(ValueError, match="square"):
        inducing_grid(10)
    assert [n for n in range(1, 30) if inducing_side_allowed(n)] == [4, 9, 16, 25]
    assert inducing_side_allowed(2500) and not inducing_side_allowed(51 * 51)


def test_map_metrics_of_a_sparse_posterior_are_its_predicted_means():
    from evaluation.core.metrics import MapMetrics
    from rover_env import default_field

    field = default_field()
    rng = np.random.default_rng(6)
    x = rng.uniform(0.0, 20.0, size=(30, 2))
    post = SparseGPPosterior.from_data(field.domain, x, field(x), HYPER, inducing_points=100)
    metrics = MapMetrics(field, resolution=12)
    np.testing.assert_allclose(metrics.posterior_mean(post), post.predict(metrics.points)[0], rtol=0, atol=1e-10)
    grown = post.condition(x[:3] + 0.5, field(x[:3] + 0.5))
    np.testing.assert_allclose(metrics.posterior_mean(grown), grown.predict(metrics.points)[0], rtol=0, atol=1e-10)
