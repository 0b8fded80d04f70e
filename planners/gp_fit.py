"""The GP belief's MAP fit (:func:`fit_gp`): the profiled negative log posterior and its gradient
(:func:`negative_log_posterior`), the screened L-BFGS-B search, and the warm-start policy of
long missions (:func:`warm_start_is_stale`, :func:`stale_by_growth`). The model it fits, the
priors and bounds, and the posterior it returns are :mod:`planners.gp`'s (see its docstring:
BoTorch's ``SingleTaskGP``, with ``c`` profiled out in closed form)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .gp import (GP_FITS, GP_MEANS, LENGTHSCALE_BOUNDS, LENGTHSCALE_PRIOR_SCALE, NOISE_BOUNDS, NOISE_PRIOR_LOC,
                 NOISE_PRIOR_SCALE, GPHyperparameters, GPPosterior, Standardisation, gram_cholesky,
                 lengthscale_prior_loc, normalise, se_kernel)


def _log_normal_log_density(log_x: np.ndarray, loc: float, scale: float):
    """log p(x) for x ~ LogNormal(loc, scale) as a function of log x, and its d/d(log x)."""
    z = (log_x - loc) / scale
    value = -log_x - math.log(scale * math.sqrt(2.0 * math.pi)) - 0.5 * z**2
    return value, -1.0 - z / scale


def _gls_constant(chol: np.ndarray, targets: np.ndarray) -> tuple[float, np.ndarray]:
    """The likelihood's best constant ``c = 1' K^-1 z / 1' K^-1 1`` and ``alpha = K^-1 (z - c)``,
    from the lower Cholesky factor of ``K`` (the profile of ``ConstantMean``)."""
    import scipy.linalg  # loaded on first use: parsing a command line needs no LAPACK

    ones_solved = scipy.linalg.cho_solve((chol, True), np.ones(len(targets)), check_finite=False)
    targets_solved = scipy.linalg.cho_solve((chol, True), targets, check_finite=False)
    constant = float(targets_solved.sum() / ones_solved.sum())
    return constant, targets_solved - constant * ones_solved


def _likelihood_terms(theta, inputs, targets, fixed_noise, mean):
    """``(K_f, noise, chol, alpha, nll)`` at ``theta``, or None where ``K`` is not positive
    definite; ``alpha = K^-1 (z - c)`` with ``c`` profiled (``mean="constant"``) or 0."""
    import scipy.linalg  # loaded on first use: parsing a command line needs no LAPACK

    n, dim = inputs.shape
    kf = se_kernel(inputs, inputs, np.exp(theta[:dim]))
    noise = float(np.exp(theta[dim])) if fixed_noise is None else fixed_noise
    gram = kf.copy()
    gram[np.diag_indices(n)] += noise
    chol, info = scipy.linalg.lapack.dpotrf(gram, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        return None
    if mean == "zero":
        residual = targets
        alpha = scipy.linalg.cho_solve((chol, True), targets, check_finite=False)
    else:
        constant, alpha = _gls_constant(chol, targets)
        residual = targets - constant
    nll = 0.5 * residual @ alpha + np.log(np.diag(chol)).sum() + 0.5 * n * math.log(2 * math.pi)
    return kf, noise, chol, alpha, nll


def _minus_log_prior(nll: float, theta: np.ndarray, dim: int, noise_fitted: bool):
    """``nll - log p(theta)`` and the gradient of ``log p(theta)`` in log space (the noise's
    only if it is fitted)."""
    lp, dlp = _log_normal_log_density(theta[:dim], lengthscale_prior_loc(dim), LENGTHSCALE_PRIOR_SCALE)
    loss, grad = nll - lp.sum(), np.zeros(len(theta))
    grad[:dim] = dlp
    if noise_fitted:
        lpn, dlpn = _log_normal_log_density(theta[dim], NOISE_PRIOR_LOC, NOISE_PRIOR_SCALE)
        loss -= lpn
        grad[dim] = dlpn
    return loss, grad


def negative_log_posterior(
    theta: np.ndarray, inputs: np.ndarray, targets: np.ndarray, fixed_noise: float | None = None,
    mean: str = "constant", last_factor: dict | None = None,
) -> tuple[float, np.ndarray]:
    """The MAP loss ``-log p(z | theta, c) - log p(theta)`` and its exact gradient.

    Args:
        theta: ``(d + 1,)`` log lengthscales then log noise variance (``(d,)`` when the noise is
            fixed).
        inputs: ``(N, d)`` normalised; targets: ``(N,)`` standardised.
        fixed_noise: noise variance in standardised units, or None to fit it.
        mean: ``"constant"``: ``c`` profiled out (:func:`_gls_constant`), so this is the loss at
            the best ``c`` for ``theta``; ``"zero"``: ``c = 0``.
        last_factor: a dict that, if given, receives ``theta`` and the lower Cholesky factor of
            ``K + s2 I`` there (:func:`fit_gp` reuses the last one where its fit ends).

    The gradient is ``0.5 tr((K^-1 - alpha alpha^T) dK/dtheta)`` minus the priors' gradients,
    with ``alpha = K^-1 (z - c)``, ``dK/dlog l_k = K_f * (u_ik - u_jk)^2 / l_k^2`` and
    ``dK/dlog s2 = s2 I``; the inverse comes from LAPACK ``potri`` on the Cholesky factor
    (O(N^3), no per-dimension N x N arrays). The profiled ``c`` adds no term: the loss is
    stationary in ``c`` there.
    """
    import scipy.linalg  # loaded on first use: parsing a command line needs no LAPACK

    dim = inputs.shape[1]
    terms = _likelihood_terms(theta, inputs, targets, fixed_noise, mean)
    if terms is None:
        return 1e25, np.zeros_like(theta)
    kf, noise, chol, alpha, nll = terms
    if last_factor is not None:  # the fit builds its posterior on the factor of its last evaluation
        last_factor.update(theta=np.array(theta), cholesky=chol)
    inv, _ = scipy.linalg.lapack.dpotri(chol, lower=1)
    # potri fills the lower triangle; the upper is chol's, zeros (dpotrf's clean=1). The full
    # inverse is that plus its transpose, the diagonal counted once.
    w = inv + inv.T
    np.fill_diagonal(w, np.diagonal(inv))
    w -= np.outer(alpha, alpha)
    trace_w = np.trace(w)
    w *= kf
    m = w
    row = m.sum(axis=1)
    grad = np.empty_like(theta)
    ls = np.exp(theta[:dim])
    for k in range(dim):
        x = inputs[:, k]
        grad[k] = (x * x @ row - x @ m @ x) / ls[k] ** 2  # 0.5 * sum_ij m_ij (x_i - x_j)^2 / l^2
    if fixed_noise is None:
        grad[dim] = 0.5 * noise * trace_w
    loss, prior_grad = _minus_log_prior(nll, theta, dim, fixed_noise is None)
    return float(loss), grad - prior_grad


def _loss_value(theta, inputs, targets, fixed, mean) -> float:
    """:func:`negative_log_posterior`'s value alone (no gradient); inf where K is singular."""
    terms = _likelihood_terms(theta, inputs, targets, fixed, mean)
    if terms is None:
        return math.inf
    return float(_minus_log_prior(terms[-1], theta, inputs.shape[1], fixed is None)[0])


@dataclass(frozen=True)
class FitResult:
    """A fitted posterior with the loss it reached, the evaluations spent, and the
    hyperparameters that ended on a bound of their box (e.g. ``("lengthscale 1 at 0.025",)``)."""

    posterior: GPPosterior
    loss: float
    nfev: int
    at_bounds: tuple[str, ...] = ()
    screened: bool = False  # whether this fit ran the screened search
    fit_readings: int | None = None  # the sparse belief's: the readings its hyperparameters were fitted on


def _hyperparameters_at_bounds(theta: np.ndarray, dim: int, noise_fitted: bool) -> tuple[str, ...]:
    """Names of the fitted hyperparameters within 1e-6 (in log space) of a bound."""
    names = [(f"lengthscale {k}", LENGTHSCALE_BOUNDS) for k in range(dim)]
    if noise_fitted:
        names.append(("noise variance", NOISE_BOUNDS))
    hits = []
    for (name, box), value in zip(names, theta):
        for bound in box:
            if abs(value - math.log(bound)) <= 1e-6:
                hits.append(f"{name} at {bound:g}")
    return tuple(hits)


def fit_gp(
    domain: np.ndarray,
    points: np.ndarray,
    values: np.ndarray,
    *,
    fixed_noise_variance: float | None = None,
    warm_start: GPHyperparameters | None = None,
    mean: str = "constant",
    starts: str = "screened",
    maxiter: int = 200,
    screened_readings: int | None = None,
) -> FitResult:
    """MAP-fit the hyperparameters by L-BFGS-B and return the exact posterior.

    Args:
        domain: ``(d, 2)`` bounds, metres.
        points: ``(N, d)`` metres; values: ``(N,)`` field units.
        fixed_noise_variance: the sensor noise variance in field units to fix the likelihood
            noise to, or None to fit it (the default, as ``SingleTaskGP``).
        warm_start: previous hyperparameters; a start of its own beside the fixed ones.
        mean: the prior mean, ``"constant"`` (fitted, profiled out; ``SingleTaskGP``'s) or
            ``"zero"``.
        starts: ``"screened"``, ``"fixed"`` or ``"warm"`` (below).
        screened_readings: with ``"warm"``, the readings the last screened fit saw (None: none
            has run yet).

    Starts (deterministic): the warm start if given, the priors' mode, and unit-cube
    lengthscale 0.2 with noise 0.05 (``"fixed"``: only these, local searches like
    ``fit_gpytorch_mll``'s from the priors' mode); with ``"screened"`` also the
    :data:`SCREENED_STARTS` best of :data:`SCREENING_POINTS` fixed Sobol points over a wide box
    (loss values only, one Cholesky each), which find the MAP where the loss has several basins
    (clustered readings). ``nfev`` counts loss evaluations, screening included. The
    lowest loss wins; a screened start replaces the fixed starts' best only if it is lower by
    more than rounding (``1e-9`` relative), so a fit whose fixed starts already reach the MAP
    is unchanged by the screening, bit for bit.

    ``"warm"``: one local search from the warm start alone, kept while the warm start is fresh
    (:func:`warm_start_is_stale`); where it is stale, the ``"screened"`` search instead (the
    warm start among its starts), and ``screened`` says so. At N = 2,000 a fresh warm fit costs
    about 4 loss evaluations where the screened search costs about 140.
    """
    if mean not in GP_MEANS:
        raise ValueError(f"unknown GP mean {mean!r}; allowed: {', '.join(GP_MEANS)}")
    if starts not in GP_FITS:
        raise ValueError(f"unknown GP fit starts {starts!r}; allowed: {', '.join(GP_FITS)}")
    domain = np.asarray(domain, dtype=float)
    points = np.asarray(points, dtype=float)
    values = np.asarray(values, dtype=float)
    dim = domain.shape[0]
    standardisation = Standardisation.of(values)
    inputs = normalise(points, domain)
    targets = (values - standardisation.mean) / standardisation.std
    fixed, clamped = None, False
    if fixed_noise_variance is not None:
        fixed = max(fixed_noise_variance / standardisation.std**2, NOISE_BOUNDS[0])
        clamped = fixed_noise_variance / standardisation.std**2 < NOISE_BOUNDS[0]
    fixed_starts = [GPHyperparameters.prior_mode(dim), GPHyperparameters((0.2,) * dim, 0.05)]
    if warm_start is not None:
        fixed_starts.insert(0, warm_start)
    bounds = [tuple(np.log(LENGTHSCALE_BOUNDS))] * dim
    if fixed is None:
        bounds.append(tuple(np.log(NOISE_BOUNDS)))

    last_factor: dict = {}

    def local_search(theta0):
        import scipy.optimize  # loaded on first use: the CLI parses arguments without it

        return scipy.optimize.minimize(
            negative_log_posterior, theta0, args=(inputs, targets, fixed, mean, last_factor), jac=True,
            method="L-BFGS-B", bounds=bounds, options={"maxiter": maxiter},
        )

    def warm_search(theta0):
        """The local search from a warm start, in coordinates ``u = (theta - theta0) / WARM_STEP``:
        L-BFGS-B's first trial step has length 1 (here WARM_STEP log units, the scale a MAP drifts
        by between refits) where in ``theta`` it would overshoot and backtrack."""
        import scipy.optimize

        box = [((lo - t) / WARM_STEP, (hi - t) / WARM_STEP) for (lo, hi), t in zip(bounds, theta0)]

        def scaled(u):
            loss, grad = negative_log_posterior(theta0 + WARM_STEP * u, inputs, targets, fixed, mean, last_factor)
            return loss, WARM_STEP * grad

        result = scipy.optimize.minimize(scaled, np.zeros(len(theta0)), jac=True, method="L-BFGS-B", bounds=box,
                                         options={"maxiter": maxiter})
        result.x = theta0 + WARM_STEP * result.x
        return result

    if starts == "warm":
        if warm_start is not None and not stale_by_growth(len(values), screened_readings):
            theta0 = np.clip(warm_start.to_log()[: len(bounds)], *np.array(bounds).T)
            result = warm_search(theta0)
            if not warm_start_is_stale(result, theta0, bounds):
                return _fit_result(result, result.nfev, False, domain, points, values, inputs, targets,
                                   standardisation, fixed, clamped, mean, last_factor)
            nfev = result.nfev
        else:
            nfev = 0
        fit = fit_gp(domain, points, values, fixed_noise_variance=fixed_noise_variance, warm_start=warm_start,
                     mean=mean, starts="screened", maxiter=maxiter)
        return dataclasses.replace(fit, nfev=fit.nfev + nfev)
    best, nfev = None, 0
    for start in fixed_starts:
        result = local_search(np.clip(start.to_log()[: len(bounds)], *np.array(bounds).T))
        nfev += result.nfev
        # Starts in one basin end <1e-9 apart; either pick moves theta only within L-BFGS-B's tolerance, as other CPUs do.
        if best is None or result.fun < best.fun:
            best = result
    if starts == "screened":
        nfev += SCREENING_POINTS
        for theta0 in _screened_starts(inputs, targets, fixed, mean, bounds):
            result = local_search(theta0)
            nfev += result.nfev
            # Straddling 1e-9 needs both starts in one basin, where the choice is immaterial.
            if result.fun < best.fun - 1e-9 * max(1.0, abs(best.fun)):
                best = result
    return _fit_result(best, nfev, starts == "screened", domain, points, values, inputs, targets,
                       standardisation, fixed, clamped, mean, last_factor)


def _fit_result(best, nfev, screened, domain, points, values, inputs, targets, standardisation, fixed,
                clamped, mean, last_factor) -> FitResult:
    """The :class:`FitResult` of the local search ``best`` (scipy's result); its posterior on the
    Cholesky factor of the last loss evaluation where that was at ``best.x`` (with the noise
    fitted: a fixed noise enters the posterior as ``exp(log(s2))``, the loss as ``s2``)."""
    dim = domain.shape[0]
    at_bounds = _hyperparameters_at_bounds(best.x, dim, fixed is None)
    if clamped:  # the sensor noise is below the likelihood's floor in these standardised units
        at_bounds += (f"noise variance at {NOISE_BOUNDS[0]:g} (the fixed sensor noise, clamped up)",)
    theta = best.x if fixed is None else np.append(best.x, math.log(fixed))
    hyper = GPHyperparameters.from_log(theta)
    if fixed is None and np.array_equal(last_factor.get("theta"), best.x):
        chol = last_factor["cholesky"]
    else:
        chol = gram_cholesky(inputs, hyper)  # one factorisation for the constant and the posterior
    if mean != "zero":
        hyper = dataclasses.replace(hyper, constant_mean=_gls_constant(chol, targets)[0])
    posterior = GPPosterior.from_data(domain, points, values, hyper, standardisation, cholesky=chol)
    return FitResult(posterior, float(best.fun), nfev, at_bounds, screened)


# The warm start's staleness (``starts="warm"``). The screened search chose a basin of the MAP
# loss for the readings it saw; a local search from the last fit stays in that basin. It is
# trusted while the readings have grown by less than STALE_GROWTH times since that screened fit
# (the loss's landscape changes slowly as readings accrue: each reading adds one term of N), and
# while its own search converged and moved no hyperparameter by SCREENING_SEPARATION or more
# (one log unit, a factor e: the distance that separates the screening's basins), nor onto a
# bound it was not on. Otherwise the warm start is stale and the screened search runs. Below
# MIN_WARM_READINGS readings it is always stale: there the loss's basins move from one refit to
# the next (a warm search from 20 readings ended 0.6 above the MAP at 25 in the warm-fit
# MAP-quality test), and the screening costs milliseconds.
STALE_GROWTH = 2.0
MIN_WARM_READINGS = 100
WARM_STEP = 0.05  # log units: the warm search's unit of length


def stale_by_growth(readings: int, screened_readings: int | None) -> bool:
    """Whether ``readings`` are too few to trust a warm start (under :data:`MIN_WARM_READINGS`)
    or have outgrown the last screened fit's ``screened_readings`` (at least
    :data:`STALE_GROWTH` times as many, or no screened fit yet)."""
    return (readings < MIN_WARM_READINGS or screened_readings is None
            or readings >= STALE_GROWTH * screened_readings)


def warm_start_is_stale(result, theta0: np.ndarray, bounds) -> bool:
    """Whether the local search ``result`` (scipy's) from the warm start ``theta0`` (log space,
    clipped to ``bounds``) says the warm start is stale: it did not converge, it moved a
    hyperparameter by :data:`SCREENING_SEPARATION` or more, or it ended on a bound that
    ``theta0`` was not on."""
    if not result.success:
        return True
    if np.max(np.abs(result.x - theta0)) >= SCREENING_SEPARATION:
        return True
    box = np.array(bounds)

    def on_bound(theta):
        return (np.abs(theta - box[:, 0]) <= 1e-6) | (np.abs(theta - box[:, 1]) <= 1e-6)

    return bool(np.any(on_bound(result.x) & ~on_bound(theta0)))


SCREENING_POINTS = 64
SCREENED_STARTS = 3
SCREENING_SEPARATION = 1.0  # log units between screened starts (a factor e in each)
# The screening box in log space: lengthscales up to 4 unit-cube widths, noise up to 1
# (standardised units); longer lengthscales or more noise all look alike to the screening. It
# reaches one log unit below the lower bounds and is clipped to them, so about one point in six
# lies on each lengthscale's lower face (one in ten on the noise's), where MAP fits of short,
# noisy data often end.
_SCREENING_LENGTHSCALES = (math.log(LENGTHSCALE_BOUNDS[0]) - 1.0, math.log(4.0))
_SCREENING_NOISE = (math.log(NOISE_BOUNDS[0]) - 1.0, 0.0)


def _screened_starts(inputs, targets, fixed, mean, bounds) -> list[np.ndarray]:
    """Up to :data:`SCREENED_STARTS` low-loss points of a fixed Sobol design (seed 0), each at
    least :data:`SCREENING_SEPARATION` (log units) from the lower-loss ones picked before it, so
    the starts fall in different basins."""
    import scipy.stats

    dim = len(bounds)
    unit = scipy.stats.qmc.Sobol(dim, scramble=True, rng=0).random(SCREENING_POINTS)
    box = np.array([_SCREENING_LENGTHSCALES] * inputs.shape[1] + ([_SCREENING_NOISE] if fixed is None else []))
    thetas = np.clip(box[:, 0] + unit * (box[:, 1] - box[:, 0]), *np.array(bounds).T)
    losses = [_loss_value(theta, inputs, targets, fixed, mean) for theta in thetas]
    picked: list[np.ndarray] = []
    # Exact ties are equal (clipped) thetas, the same start; distinct points' losses tie only by chance, in an ulp.
    for k in np.argsort(losses, kind="stable"):
        if len(picked) == SCREENED_STARTS or not math.isfinite(losses[k]):
            break
        if all(np.max(np.abs(thetas[k] - p)) >= SCREENING_SEPARATION for p in picked):
            picked.append(thetas[k])
    return picked


def profiled_constant(theta: np.ndarray, inputs: np.ndarray, targets: np.ndarray) -> float:
    """The best constant mean for ``theta = [log l_1..log l_d, log s2]``: ``1' K^-1 z / 1' K^-1 1``."""
    return _gls_constant(gram_cholesky(inputs, GPHyperparameters.from_log(theta)), targets)[0]
