"""A JAX twin of :func:`planners.gp_fit.negative_log_posterior`, differentiated by ``jax.grad``.

Not on the hot path: it is the autodiff reference the tests check the hand-written numpy
gradient against, and the alternative ``rover-ipp bench`` times. The numpy gradient is the
one the fit uses: on the 2-core CPU machine it is 1.6-3.5 x faster at N = 100-200 and on par
below, and jit would recompile at every new N (docs/benchmarks.md, "GP gradient: numpy or JAX").
"""

from __future__ import annotations

import math
from functools import lru_cache

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

from .gp import (LENGTHSCALE_PRIOR_SCALE, NOISE_PRIOR_LOC, NOISE_PRIOR_SCALE,  # noqa: E402
                 lengthscale_prior_loc)


def _log_normal(log_x, loc, scale):
    return -log_x - math.log(scale * math.sqrt(2 * math.pi)) - 0.5 * ((log_x - loc) / scale) ** 2


def negative_log_posterior_jax(theta, inputs, targets):
    """The MAP loss with fitted noise and the profiled constant mean;
    ``theta = [log l_1..log l_d, log s2]``."""
    dim = inputs.shape[1]
    ls, noise = jnp.exp(theta[:dim]), jnp.exp(theta[dim])
    scaled = inputs / ls
    d2 = jnp.sum((scaled[:, None, :] - scaled[None, :, :]) ** 2, axis=-1)
    gram = jnp.exp(-0.5 * d2) + noise * jnp.eye(inputs.shape[0])
    chol = jnp.linalg.cholesky(gram)
    kinv_ones = jax.scipy.linalg.cho_solve((chol, True), jnp.ones(inputs.shape[0]))
    targets = targets - kinv_ones @ targets / jnp.sum(kinv_ones)
    alpha = jax.scipy.linalg.cho_solve((chol, True), targets)
    n = inputs.shape[0]
    nll = 0.5 * targets @ alpha + jnp.sum(jnp.log(jnp.diag(chol))) + 0.5 * n * math.log(2 * math.pi)
    prior = jnp.sum(_log_normal(theta[:dim], lengthscale_prior_loc(dim), LENGTHSCALE_PRIOR_SCALE))
    prior += _log_normal(theta[dim], NOISE_PRIOR_LOC, NOISE_PRIOR_SCALE)
    return nll - prior


@lru_cache(maxsize=None)
def value_and_grad_jit():
    """The jit-compiled ``(loss, grad)``; compiles once per input shape."""
    return jax.jit(jax.value_and_grad(negative_log_posterior_jax))
