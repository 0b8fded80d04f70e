"""The GP belief against textbook computations written out here, independently of planners.gp."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np
import pytest
import scipy.optimize
import scipy.stats
from scipy.stats import qmc

from planners.gp import GP_MEANS, GPHyperparameters, GPPosterior, Standardisation
from planners.gp_fit import fit_gp, negative_log_posterior, profiled_constant

jax.config.update("jax_enable_x64", True)

DOMAIN = np.array([[0.0, 20.0], [-5.0, 15.0]])
HYPER = GPHyperparameters((0.23, 0.31), 0.02)


# ------------------------------------------------------------------------------------------
# independent reference implementations
def ref_kernel(a, b, lengthscales):
    """ARD SE kernel by explicit pairwise differences (no expansion of the square)."""
    diff = (a[:, None, :] - b[None, :, :]) / np.asarray(lengthscales)
    return np.exp(-0.5 * np.sum(diff**2, axis=-1))


def ref_normalise(points, domain):
    lo, hi = domain[:, 0], domain[:, 1]
    return (points - lo) / (hi - lo)


def ref_predict(domain, x, y, xs, lengthscales, noise, mean=None, std=None, constant=0.0):
    """Rasmussen & Williams Algorithm 2.1 on normalised inputs and standardised outputs, with
    the prior mean ``constant`` (standardised units): ``mu = c + k*' K^-1 (z - c)``."""
    mean = y.mean() if mean is None else mean
    std = y.std(ddof=1) if std is None else std
    u, us = ref_normalise(x, domain), ref_normalise(xs, domain)
    z = (y - mean) / std
    chol = np.linalg.cholesky(ref_kernel(u, u, lengthscales) + noise * np.eye(len(u)))
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, z - constant))
    k_star = ref_kernel(u, us, lengthscales)
    f_mean = constant + k_star.T @ alpha
    v = np.linalg.solve(chol, k_star)
    f_var = np.diag(ref_kernel(us, us, lengthscales)) - np.sum(v * v, axis=0)
    return f_mean * std + mean, f_var * std**2


def random_data(rng, n, domain=DOMAIN):
    x = rng.uniform(domain[:, 0], domain[:, 1], size=(n, 2))
    y = 3.0 + 2.0 * np.sin(x[:, 0] / 3.0) * np.cos(x[:, 1] / 4.0) + 0.1 * rng.normal(size=n)
    return x, y


def ref_loss(theta, inputs, targets, fixed_noise=None, mean="constant"):
    """The MAP loss with scipy.stats densities (multivariate normal and log-normal); with
    ``mean="constant"`` the constant is found by a scalar search, not a closed form."""
    dim = inputs.shape[1]
    ls = np.exp(theta[:dim])
    noise = np.exp(theta[dim]) if fixed_noise is None else fixed_noise
    gram = ref_kernel(inputs, inputs, ls) + noise * np.eye(len(inputs))
    density = scipy.stats.multivariate_normal(np.zeros(len(inputs)), gram)
    if mean == "zero":
        nll = -density.logpdf(targets)
    else:
        nll = scipy.optimize.minimize_scalar(lambda c: -density.logpdf(targets - c), bracket=(-3, 3),
                                             options={"xtol": 1e-12}).fun
    loc = math.sqrt(2.0) + 0.5 * math.log(dim)
    prior = scipy.stats.lognorm(s=math.sqrt(3.0), scale=math.exp(loc)).logpdf(ls).sum()
    if fixed_noise is None:
        prior += scipy.stats.lognorm(s=1.0, scale=math.exp(-4.0)).logpdf(noise)
    return nll - prior


def jax_loss(theta, inputs, targets, fixed_noise=None, mean="constant"):
    """The same loss in jax, for jax.grad; the constant is differentiated through as a function
    of theta (no use of the loss being stationary in it)."""
    n, dim = inputs.shape
    ls = jnp.exp(theta[:dim])
    noise = jnp.exp(theta[dim]) if fixed_noise is None else fixed_noise
    diff = (inputs[:, None, :] - inputs[None, :, :]) / ls
    gram = jnp.exp(-0.5 * jnp.sum(diff**2, axis=-1)) + noise * jnp.eye(n)
    chol = jnp.linalg.cholesky(gram)
    if mean == "constant":
        kinv_ones = jax.scipy.linalg.cho_solve((chol, True), jnp.ones(n))
        targets = targets - kinv_ones @ targets / jnp.sum(kinv_ones)
    alpha = jax.scipy.linalg.cho_solve((chol, True), targets)
    nll = 0.5 * targets @ alpha + jnp.sum(jnp.log(jnp.diag(chol))) + 0.5 * n * jnp.log(2 * jnp.pi)

    def log_lognormal(x, loc, scale):
        return -jnp.log(x) - jnp.log(scale * jnp.sqrt(2 * jnp.pi)) - 0.5 * ((jnp.log(x) - loc) / scale) ** 2

    loss = nll - jnp.sum(log_lognormal(ls, jnp.sqrt(2.0) + 0.5 * jnp.log(dim), jnp.sqrt(3.0)))
    if fixed_noise is None:
        loss = loss - log_lognormal(noise, -4.0, 1.0)
    return loss


# ------------------------------------------------------------------------------------------
# exact posterior
@pytest.mark.parametrize("constant", [0.0, -0.7])
def test_from_data_predictions_match_rasmussen_williams_algorithm_2_1(constant):
    """With the prior mean ``c`` (BoTorch's ConstantMean; 0 for the zero mean)."""
    rng = np.random.default_rng(0)
    x, y = random_data(rng, 30)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(50, 2))
    hyper = GPHyperparameters(HYPER.lengthscales, HYPER.noise_variance, constant)
    post = GPPosterior.from_data(DOMAIN, x, y, hyper)
    mean, var = post.predict(xs)
    ref_mean, ref_var = ref_predict(DOMAIN, x, y, xs, HYPER.lengthscales, HYPER.noise_variance,
                                    constant=constant)
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, ref_var, rtol=0, atol=1e-10)
    np.testing.assert_allclose(post.predict(xs)[0], ref_mean, rtol=0, atol=1e-10)
    assert post.standardisation.mean == pytest.approx(y.mean(), abs=1e-14)
    assert post.standardisation.std == pytest.approx(y.std(ddof=1), rel=1e-14)


def test_predict_keeps_leading_batch_shape():
    rng = np.random.default_rng(1)
    x, y = random_data(rng, 12)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(3, 4, 2))
    mean, var = post.predict(xs)
    assert mean.shape == var.shape == (3, 4)
    flat_mean, flat_var = post.predict(xs.reshape(-1, 2))
    np.testing.assert_array_equal(mean.reshape(-1), flat_mean)
    np.testing.assert_array_equal(var.reshape(-1), flat_var)


def test_train_points_and_best_value_round_trip_to_field_units():
    rng = np.random.default_rng(2)
    x, y = random_data(rng, 9)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    np.testing.assert_allclose(post.train_points, x, rtol=0, atol=1e-12)
    assert post.best_observed_value == y.max()
    assert post.num_observations == 9


@pytest.mark.parametrize("num_new", [1, 4])
def test_condition_equals_from_data_on_concatenated_data(num_new):
    rng = np.random.default_rng(10 + num_new)
    x, y = random_data(rng, 25 + num_new)
    stdz = Standardisation(mean=1.7, std=2.3)
    base = GPPosterior.from_data(DOMAIN, x[:25], y[:25], HYPER, stdz)
    conditioned = base.condition(x[25:], y[25:])
    full = GPPosterior.from_data(DOMAIN, x, y, HYPER, stdz)
    for name in ("train_inputs", "train_targets", "observed_values", "chol_inv", "alpha"):
        np.testing.assert_allclose(getattr(conditioned, name), getattr(full, name),
                                   rtol=0, atol=1e-9, err_msg=name)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(40, 2))
    for a, b in zip(conditioned.predict(xs), full.predict(xs)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert conditioned.standardisation == stdz
    assert conditioned.hyperparameters == HYPER


def test_condition_returns_new_posterior_and_leaves_original_unchanged_and_read_only():
    rng = np.random.default_rng(3)
    x, y = random_data(rng, 15)
    post = GPPosterior.from_data(DOMAIN, x[:12], y[:12], HYPER)
    names = ("domain", "train_inputs", "train_targets", "observed_values", "chol_inv", "alpha")
    before = {name: np.array(getattr(post, name), copy=True) for name in names}
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(10, 2))
    prediction_before = post.predict(xs)
    new = post.condition(x[12:], y[12:])
    assert new is not post
    assert post.num_observations == 12 and new.num_observations == 15
    for name in names:
        np.testing.assert_array_equal(getattr(post, name), before[name], err_msg=name)
        for obj in (post, new):
            array = getattr(obj, name)
            with pytest.raises(ValueError):
                array[(0,) * array.ndim] = 123.0
    for a, b in zip(post.predict(xs), prediction_before):
        np.testing.assert_array_equal(a, b)


def test_from_data_does_not_freeze_the_callers_domain_array():
    rng = np.random.default_rng(4)
    x, y = random_data(rng, 10)
    domain = DOMAIN.copy()
    GPPosterior.from_data(domain, x, y, HYPER)
    assert domain.flags.writeable, "from_data made the caller's domain array read-only"


def test_from_data_does_not_alias_the_callers_values():
    """An immutable posterior must not change when the caller reuses its values buffer."""
    rng = np.random.default_rng(4)
    x, y = random_data(rng, 10)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    best = post.best_observed_value
    y[np.argmax(y)] = 1e6
    assert post.best_observed_value == best, "observed_values aliases the caller's values"
    assert not np.shares_memory(post.observed_values, y)


def test_fantasy_path_moments_match_sequential_refit_on_fantasised_means():
    rng = np.random.default_rng(5)
    x, y = random_data(rng, 20)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    paths = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(7, 3, 2))
    paths[0, 1] = paths[0, 0] + 0.3  # strongly correlated consecutive via-points
    means, variances = post.fantasy_path_moments(paths)
    assert means.shape == variances.shape == (7, 3)
    stdz = post.standardisation
    for p, path in enumerate(paths):
        points, values = x.copy(), y.copy()
        for i, via in enumerate(path):
            fresh = GPPosterior.from_data(DOMAIN, points, values, HYPER, stdz)
            mean, var = fresh.predict(via[None])
            assert means[p, i] == pytest.approx(mean[0], abs=1e-9)
            assert variances[p, i] == pytest.approx(var[0], abs=1e-9)
            points = np.vstack([points, via])
            values = np.append(values, mean[0])


def test_fantasy_variances_shrink_along_a_path_revisiting_the_same_point():
    """Revisiting a point after a noisy fantasy reading: s2' = s2 - s2^2 / (s2 + noise)."""
    rng = np.random.default_rng(6)
    x, y = random_data(rng, 10)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    point = np.array([7.0, 3.0])
    _, variances = post.fantasy_path_moments(np.tile(point, (1, 2, 1)))
    _, prior_var = post.predict(point[None])
    s2 = prior_var[0] / post.standardisation.std**2
    expected = s2 - s2**2 / (s2 + HYPER.noise_variance)
    assert variances[0, 0] == pytest.approx(prior_var[0], abs=1e-12)
    assert variances[0, 1] == pytest.approx(expected * post.standardisation.std**2, abs=1e-10)


# ------------------------------------------------------------------------------------------
# MAP loss
def _loss_problem(seed, n=25):
    rng = np.random.default_rng(seed)
    x, y = random_data(rng, n)
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    return rng, inputs, targets


@pytest.mark.parametrize("mean", GP_MEANS)
@pytest.mark.parametrize("theta", [[-1.3, -0.9, -3.5], [0.2, -2.0, -1.0], [-2.5, 0.5, -6.0]])
def test_negative_log_posterior_value_matches_scipy_densities(theta, mean):
    _, inputs, targets = _loss_problem(20)
    targets = targets + 0.8  # a constant the zero mean cannot explain
    theta = np.array(theta)
    loss, _ = negative_log_posterior(theta, inputs, targets, mean=mean)
    assert loss == pytest.approx(ref_loss(theta, inputs, targets, mean=mean), rel=1e-10, abs=1e-9)
    loss_fixed, _ = negative_log_posterior(theta[:2], inputs, targets, fixed_noise=0.07, mean=mean)
    assert loss_fixed == pytest.approx(ref_loss(theta[:2], inputs, targets, 0.07, mean), rel=1e-10, abs=1e-9)


def test_the_profiled_constant_never_loses_to_zero():
    _, inputs, targets = _loss_problem(20)
    for shift in (0.0, 0.5, -2.0):
        theta = np.array([-1.3, -0.9, -3.5])
        constant = negative_log_posterior(theta, inputs, targets + shift)[0]
        zero = negative_log_posterior(theta, inputs, targets + shift, mean="zero")[0]
        assert constant <= zero + 1e-12


@pytest.mark.parametrize("mean", GP_MEANS)
@pytest.mark.parametrize("theta", [[-1.3, -0.9, -3.5], [0.2, -2.0, -1.0], [-2.5, 0.5, -6.0]])
def test_negative_log_posterior_gradient_matches_central_differences(theta, mean):
    _, inputs, targets = _loss_problem(21)
    targets = targets - 0.6
    theta = np.array(theta)
    for th, fixed in ((theta, None), (theta[:2], 0.05)):
        _, grad = negative_log_posterior(th, inputs, targets, fixed, mean)
        assert grad.shape == th.shape
        h = 1e-5
        fd = np.empty_like(th)
        for k in range(len(th)):
            step = np.zeros_like(th)
            step[k] = h
            fd[k] = (negative_log_posterior(th + step, inputs, targets, fixed, mean)[0]
                     - negative_log_posterior(th - step, inputs, targets, fixed, mean)[0]) / (2 * h)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("mean", GP_MEANS)
@pytest.mark.parametrize("fixed", [None, 0.05])
def test_negative_log_posterior_value_and_gradient_match_jax_autodiff(fixed, mean):
    rng, inputs, targets = _loss_problem(22)
    targets = targets + 1.1
    value_and_grad = jax.jit(jax.value_and_grad(jax_loss), static_argnums=(3, 4))
    for _ in range(4):
        theta = rng.uniform([-2.5, -2.5, -6.0], [0.5, 0.5, 0.0])
        if fixed is not None:
            theta = theta[:2]
        loss, grad = negative_log_posterior(theta, inputs, targets, fixed, mean)
        ref_value, ref_grad = value_and_grad(jnp.asarray(theta), jnp.asarray(inputs),
                                             jnp.asarray(targets), fixed, mean)
        assert loss == pytest.approx(float(ref_value), rel=1e-10, abs=1e-9)
        np.testing.assert_allclose(grad, np.asarray(ref_grad), rtol=1e-8, atol=1e-8)


# ------------------------------------------------------------------------------------------
# fit
def _gp_sample(seed, n=40, lengthscale=0.25, noise_std=0.05):
    rng = np.random.default_rng(seed)
    x = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(n, 2))
    u = ref_normalise(x, DOMAIN)
    cov = ref_kernel(u, u, (lengthscale, lengthscale)) + 1e-10 * np.eye(n)
    f = np.linalg.cholesky(cov) @ rng.normal(size=n)
    return x, 5.0 + 2.0 * f + noise_std * rng.normal(size=n)


def test_fit_gp_reaches_a_loss_no_worse_than_each_start_and_reports_it():
    x, y = _gp_sample(30)
    fit = fit_gp(DOMAIN, x, y)
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    theta = fit.posterior.hyperparameters.to_log()
    assert fit.loss == pytest.approx(negative_log_posterior(theta, inputs, targets)[0], abs=1e-8)
    for start in (GPHyperparameters.prior_mode(2), GPHyperparameters((0.2, 0.2), 0.05)):
        assert fit.loss <= negative_log_posterior(start.to_log(), inputs, targets)[0]
    # the data came from lengthscale 0.25 (unit cube): the MAP should be of that order
    assert all(0.1 < ls < 0.6 for ls in fit.posterior.hyperparameters.lengthscales)
    assert fit.posterior.standardisation == Standardisation.of(y)
    hyper = fit.posterior.hyperparameters
    ref_mean, ref_var = ref_predict(DOMAIN, x, y, x[:5], hyper.lengthscales, hyper.noise_variance,
                                    constant=hyper.constant_mean)
    np.testing.assert_allclose(fit.posterior.predict(x[:5])[0], ref_mean, atol=1e-10)
    np.testing.assert_allclose(fit.posterior.predict(x[:5])[1], ref_var, atol=1e-10)
    assert fit.nfev > 0


def test_fit_gp_is_a_local_minimum_of_the_map_loss():
    x, y = _gp_sample(31)
    fit = fit_gp(DOMAIN, x, y)
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    theta = fit.posterior.hyperparameters.to_log()
    rng = np.random.default_rng(0)
    for _ in range(20):
        perturbed = theta + 0.05 * rng.normal(size=theta.shape)
        assert negative_log_posterior(perturbed, inputs, targets)[0] >= fit.loss - 1e-6


def test_fit_gp_warm_start_is_no_worse_than_the_warm_start():
    x, y = _gp_sample(32)
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    warm = GPHyperparameters((0.3, 0.2), 0.003)
    fit = fit_gp(DOMAIN, x, y, warm_start=warm)
    assert fit.loss <= negative_log_posterior(warm.to_log(), inputs, targets)[0]


def test_fit_gp_with_fixed_noise_uses_sensor_variance_over_y_variance():
    x, y = _gp_sample(33, noise_std=0.3)
    fit = fit_gp(DOMAIN, x, y, fixed_noise_variance=0.09)
    expected = 0.09 / y.std(ddof=1) ** 2
    assert fit.posterior.hyperparameters.noise_variance == pytest.approx(expected, rel=1e-12)
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    log_ls = np.log(fit.posterior.hyperparameters.lengthscales)
    assert fit.loss == pytest.approx(
        negative_log_posterior(log_ls, inputs, targets, fixed_noise=expected)[0], abs=1e-8)
    start = np.log(GPHyperparameters.prior_mode(2).lengthscales)
    assert fit.loss <= negative_log_posterior(start, inputs, targets, fixed_noise=expected)[0]


# ------------------------------------------------------------------------------------------
# the constant mean (BoTorch's ConstantMean)
HYPER_C = GPHyperparameters((0.23, 0.31), 0.02, constant_mean=-0.7)


def test_far_from_every_reading_the_belief_reverts_to_the_prior_mean():
    rng = np.random.default_rng(40)
    x, y = random_data(rng, 30)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER_C)
    far = post.predict(np.array([[1e4, 1e4]]))[0][0]
    assert far == pytest.approx(post.prior_mean, abs=1e-12)
    assert post.prior_mean == pytest.approx(-0.7 * y.std(ddof=1) + y.mean(), abs=1e-12)
    zero = GPPosterior.from_data(DOMAIN, x, y, HYPER)
    assert zero.predict(np.array([[1e4, 1e4]]))[0][0] == pytest.approx(y.mean(), abs=1e-12)


@pytest.mark.parametrize("num_new", [1, 5])
def test_conditioning_keeps_the_constant_and_equals_a_refit(num_new):
    rng = np.random.default_rng(41 + num_new)
    x, y = random_data(rng, 20 + num_new)
    base = GPPosterior.from_data(DOMAIN, x[:20], y[:20], HYPER_C)
    conditioned = base.condition(x[20:], y[20:])
    assert conditioned.constant_mean == -0.7
    assert conditioned.hyperparameters == HYPER_C and conditioned.standardisation == base.standardisation
    full = GPPosterior.from_data(DOMAIN, x, y, HYPER_C, base.standardisation)
    np.testing.assert_allclose(conditioned.alpha, full.alpha, rtol=0, atol=1e-9)
    xs = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(40, 2))
    for a, b in zip(conditioned.predict(xs), full.predict(xs)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_fantasy_path_moments_with_a_constant_match_sequential_refits():
    rng = np.random.default_rng(43)
    x, y = random_data(rng, 15)
    post = GPPosterior.from_data(DOMAIN, x, y, HYPER_C)
    path = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(1, 3, 2))
    means, variances = post.fantasy_path_moments(path)
    fantasy = post
    for i, via in enumerate(path[0]):
        mean, var = fantasy.predict(via[None])
        assert means[0, i] == pytest.approx(mean[0], abs=1e-9)
        assert variances[0, i] == pytest.approx(var[0], abs=1e-9)
        fantasy = fantasy.condition(via[None], mean)


def test_fitted_constant_is_the_likelihoods_maximiser_found_by_a_scalar_search():
    rng = np.random.default_rng(44)
    # as late in a mission: most readings on a peak, a few on the background
    peak = np.array([5.0, 6.0]) + rng.normal(0.0, 0.7, size=(25, 2))
    x = np.vstack([peak, rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(10, 2))])
    y = 2.0 * np.exp(-np.sum((x - [5.0, 6.0]) ** 2, axis=1) / 4.0) - 0.5 + 0.05 * rng.normal(size=35)
    fit = fit_gp(DOMAIN, x, y)
    hyper = fit.posterior.hyperparameters
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)
    gram = ref_kernel(inputs, inputs, hyper.lengthscales) + hyper.noise_variance * np.eye(len(x))
    density = scipy.stats.multivariate_normal(np.zeros(len(x)), gram)
    best = scipy.optimize.minimize_scalar(lambda c: -density.logpdf(targets - c), bracket=(-3, 3),
                                          options={"xtol": 1e-12})
    assert hyper.constant_mean == pytest.approx(best.x, abs=1e-6)
    assert hyper.constant_mean < -0.3  # below the readings' mean, toward the background
    assert profiled_constant(hyper.to_log(), inputs, targets) == pytest.approx(hyper.constant_mean, abs=1e-12)


def test_fit_is_a_joint_minimum_over_hyperparameters_and_constant():
    """Perturbing (log l, log s2, c) together never lowers the unprofiled loss below the fit's."""
    x, y = _gp_sample(45, n=35)
    fit = fit_gp(DOMAIN, x, y)
    hyper = fit.posterior.hyperparameters
    inputs = ref_normalise(x, DOMAIN)
    targets = (y - y.mean()) / y.std(ddof=1)

    def joint_loss(theta_c):
        return ref_loss(theta_c[:3], inputs, targets - theta_c[3], mean="zero")

    optimum = np.append(hyper.to_log(), hyper.constant_mean)
    assert joint_loss(optimum) == pytest.approx(fit.loss, abs=1e-8)
    rng = np.random.default_rng(1)
    for _ in range(20):
        assert joint_loss(optimum + 0.03 * rng.normal(size=4)) >= fit.loss - 1e-7
    polished = scipy.optimize.minimize(joint_loss, optimum, method="Nelder-Mead",
                                       options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 4000})
    assert polished.fun >= fit.loss - 1e-7


def test_zero_mean_fit_has_no_constant_and_best_mean_at_observations_is_the_max_prediction():
    x, y = _gp_sample(46)
    fit = fit_gp(DOMAIN, x, y, mean="zero")
    assert fit.posterior.constant_mean == 0.0
    post = fit.posterior
    assert post.best_mean_at_observations == pytest.approx(post.predict(x)[0].max(), abs=1e-12)
    assert post.best_mean_at_observations < post.best_observed_value  # the noise is smoothed away
    with pytest.raises(ValueError, match="unknown GP mean"):
        fit_gp(DOMAIN, x, y, mean="linear")
    with pytest.raises(ValueError, match="unknown GP fit starts"):
        fit_gp(DOMAIN, x, y, starts="many")


def test_a_fit_that_ends_on_a_bound_says_so():
    rng = np.random.default_rng(47)
    x = rng.uniform(DOMAIN[:, 0], DOMAIN[:, 1], size=(25, 2))
    y = rng.normal(size=25)  # white noise: lengthscales collapse to the lower bound or noise explains all
    fit = fit_gp(DOMAIN, x, y, fixed_noise_variance=1e-6)
    hyper = fit.posterior.hyperparameters
    expected = tuple(f"lengthscale {k} at 0.025" for k in range(2) if abs(hyper.lengthscales[k] - 0.025) < 1e-8)
    clamped = ("noise variance at 0.0001 (the fixed sensor noise, clamped up)",)  # 1e-6 is below the floor
    assert expected and fit.at_bounds == expected + clamped
    smooth = fit_gp(DOMAIN, *_gp_sample(48))
    assert smooth.at_bounds == ()


# ------------------------------------------------------------------------------------------
# MAP quality: the fit against a wide multi-start reference search
SEED = 2026


def _map_data_sets():
    """40 data sets: N from 5 to 300; the paper's field and three other shapes; spread and
    clustered inputs; the field's default 20 x 20 m domain."""
    from rover_env import default_field

    field, rng = default_field(), np.random.default_rng(SEED)
    sizes = (5, 8, 12, 20, 30, 50, 80, 120, 200, 300)
    shapes = [field,
              lambda p: np.sin(p[:, 0] / 2.0) * np.cos(p[:, 1] / 3.0) + 0.1 * p[:, 0],
              lambda p: np.exp(-((p[:, 0] - 14) ** 2 + (p[:, 1] - 4) ** 2) / 2.0),
              lambda p: 0.2 * p[:, 0] - 0.1 * p[:, 1]]
    sets = []
    for k in range(40):
        n, shape, clustered = sizes[k % 10], shapes[k // 10], k % 2 == 1
        if clustered:
            centres = rng.uniform(3.0, 17.0, size=(3, 2))
            x = np.clip(centres[rng.integers(0, 3, n)] + rng.normal(0.0, 1.0, (n, 2)), 0.0, 20.0)
        else:
            x = rng.uniform(0.0, 20.0, size=(n, 2))
        sets.append((x, shape(x) + 0.3 * rng.normal(size=n)))
    return sets


@pytest.mark.slow
@pytest.mark.parametrize("mean", GP_MEANS)
def test_fit_reaches_the_best_of_32_sobol_starts_on_40_data_sets(mean):
    from planners.gp import LENGTHSCALE_BOUNDS, NOISE_BOUNDS

    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    bounds = np.log(np.array([LENGTHSCALE_BOUNDS, LENGTHSCALE_BOUNDS, NOISE_BOUNDS]))
    gaps = []
    for k, (x, y) in enumerate(_map_data_sets()):
        fit = fit_gp(domain, x, y, mean=mean)
        inputs = ref_normalise(x, domain)
        targets = (y - y.mean()) / y.std(ddof=1)
        starts = qmc.Sobol(3, scramble=True, rng=100 + k).random_base2(5)  # 32, over the bounds
        reference = min(
            scipy.optimize.minimize(negative_log_posterior, bounds[:, 0] + u * (bounds[:, 1] - bounds[:, 0]),
                                    args=(inputs, targets, None, mean), jac=True, method="L-BFGS-B",
                                    bounds=list(map(tuple, bounds)), options={"maxiter": 500}).fun
            for u in starts)
        gaps.append(fit.loss - reference)
    assert max(gaps) <= 1e-6, f"worst data set {int(np.argmax(gaps))}: {max(gaps):.3g} above the reference"


def test_the_benchmarked_jax_twin_equals_the_numpy_loss_and_gradient():
    from planners.gp_jax import value_and_grad_jit

    rng, inputs, targets = _loss_problem(23)
    theta = np.array([-1.1, -0.7, -3.0])
    value, grad = value_and_grad_jit()(theta, inputs, targets + 0.4)
    loss, ref_grad = negative_log_posterior(theta, inputs, targets + 0.4)
    assert float(value) == pytest.approx(loss, rel=1e-12)
    np.testing.assert_allclose(np.asarray(grad), ref_grad, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------------------
# warm fits (gp_fit "warm") and their staleness
def _search_result(x, success=True):
    return scipy.optimize.OptimizeResult(x=np.asarray(x, dtype=float), success=success)


def test_the_warm_start_is_stale_when_its_search_fails_moves_far_or_lands_on_a_new_bound():
    from planners.gp import LENGTHSCALE_BOUNDS, NOISE_BOUNDS
    from planners.gp_fit import warm_start_is_stale

    bounds = [tuple(np.log(LENGTHSCALE_BOUNDS))] * 2 + [tuple(np.log(NOISE_BOUNDS))]
    theta0 = np.log([0.2, 0.3, 0.05])
    assert not warm_start_is_stale(_search_result(theta0 + [0.3, -0.5, 0.9]), theta0, bounds)
    assert warm_start_is_stale(_search_result(theta0 + [0.3, -0.5, 0.9], success=False), theta0, bounds)
    assert warm_start_is_stale(_search_result(theta0 + [0.0, 1.0, 0.0]), theta0, bounds)  # one log unit
    on_floor = theta0.copy()
    on_floor[2] = math.log(NOISE_BOUNDS[0])
    assert warm_start_is_stale(_search_result(on_floor), theta0, bounds)  # moved 6 log units, onto the floor
    near = theta0.copy()
    near[0] = math.log(LENGTHSCALE_BOUNDS[0]) + 0.5
    landed = near.copy()
    landed[0] = math.log(LENGTHSCALE_BOUNDS[0])
    assert warm_start_is_stale(_search_result(landed), near, bounds)  # half a log unit, but onto a bound
    assert not warm_start_is_stale(_search_result(landed), landed, bounds)  # it was on that bound already


def test_the_warm_start_is_stale_once_the_readings_have_doubled_since_the_screened_fit():
    from planners.gp_fit import stale_by_growth

    assert stale_by_growth(150, None)
    assert not stale_by_growth(199, 100) and stale_by_growth(200, 100)
    assert stale_by_growth(99, 90) and not stale_by_growth(100, 90)  # fewer than 100 readings: always screened


def test_a_fresh_warm_fit_is_one_local_search_and_a_stale_one_the_screened_search():
    rng = np.random.default_rng(21)
    x, y = random_data(rng, 130)
    first = fit_gp(DOMAIN, x[:110], y[:110])
    screened = fit_gp(DOMAIN, x, y, warm_start=first.posterior.hyperparameters)
    fresh = fit_gp(DOMAIN, x, y, warm_start=first.posterior.hyperparameters, starts="warm", screened_readings=110)
    assert not fresh.screened and fresh.nfev < 30 < screened.nfev
    assert fresh.loss == pytest.approx(screened.loss, abs=1e-6)
    stale = fit_gp(DOMAIN, x, y, warm_start=first.posterior.hyperparameters, starts="warm", screened_readings=60)
    assert stale.screened and stale.loss == screened.loss
    assert stale.posterior.hyperparameters == screened.posterior.hyperparameters
    assert stale.nfev == screened.nfev  # stale by growth: no local search of its own before the screening


@pytest.mark.slow
def test_warm_fits_on_a_geometric_schedule_reach_the_screened_fits_map_on_growing_data_sets():
    """MAP quality with the large missions' schedule: readings arrive one by one (the MAP data
    sets' fields, spread and clustered, to N = 400), a refit at every 25% more readings, each
    warm-started from the last and screened only where stale, as a mission with ``--gp-fit warm
    --refit-growth 0.25`` does. Every fit's loss is the full screened fit's on the same readings
    (1e-6, as the MAP-quality test's reference), and from 100 readings on most fits are warm."""
    from planners.gp_fit import MIN_WARM_READINGS
    from rover_env import default_field

    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    field, rng = default_field(), np.random.default_rng(SEED + 1)
    shapes = [field, lambda p: np.sin(p[:, 0] / 2.0) * np.cos(p[:, 1] / 3.0) + 0.1 * p[:, 0]]
    gaps, screened_fits, fits = [], 0, 0
    for shape in shapes:
        for clustered in (False, True):
            n = 400
            if clustered:
                centres = rng.uniform(3.0, 17.0, size=(3, 2))
                x = np.clip(centres[rng.integers(0, 3, n)] + rng.normal(0.0, 1.0, (n, 2)), 0.0, 20.0)
            else:
                x = rng.uniform(0.0, 20.0, size=(n, 2))
            y = shape(x) + 0.3 * rng.normal(size=n)
            last, screened_at, size = None, None, 5
            while size <= n:
                warm = None if last is None else last.posterior.hyperparameters
                fit = fit_gp(domain, x[:size], y[:size], warm_start=warm, starts="warm", screened_readings=screened_at)
                reference = fit_gp(domain, x[:size], y[:size], warm_start=warm)
                gaps.append(fit.loss - reference.loss)
                screened_at = size if fit.screened else screened_at
                if size >= MIN_WARM_READINGS:
                    screened_fits, fits = screened_fits + fit.screened, fits + 1
                last, size = fit, max(size + 5, math.ceil(1.25 * size))
    assert max(gaps) <= 1e-6, f"worst fit {int(np.argmax(gaps))}: {max(gaps):.3g} above the screened fit"
    assert screened_fits < fits / 2, f"{screened_fits} of {fits} fits from 100 readings on were screened"
