"""The GP belief over the hidden field: an immutable posterior, its MAP fit and its fantasies.

Model (BoTorch's ``SingleTaskGP`` with its default priors, ``Normalize`` inputs and
``Standardize`` outputs):

* inputs normalised to the unit cube by the planning domain, ``u = (x - lo) / (hi - lo)``;
* outputs standardised, ``z = (y - mean) / std`` with the ``n - 1`` std; the standardisation is
  computed at each fit and frozen until the next one;
* a constant prior mean ``c`` in standardised units (``ConstantMean``: no prior, fitted with the
  other hyperparameters by the marginal likelihood), or ``c = 0`` with ``mean="zero"`` (the
  readings' mean in field units);
* ARD squared-exponential kernel ``k(u, u') = exp(-0.5 sum_k (u_k - u'_k)^2 / l_k^2)`` with unit
  signal variance in standardised units (no output scale, as BoTorch's default), Gaussian
  likelihood with noise variance ``s2`` in standardised units;
* MAP hyperparameters with the priors ``l_k ~ LogNormal(sqrt(2) + 0.5 ln d, sqrt(3))`` and
  ``s2 ~ LogNormal(-4, 1)``, ``l_k >= 0.025`` and ``s2 >= 1e-4`` (BoTorch's constraints), or
  ``s2`` fixed to the known sensor noise.

The fit profiles ``c`` out in closed form: for fixed lengthscales and noise the likelihood's
maximiser is the generalised-least-squares constant ``c = 1' K^-1 z / 1' K^-1 1``, so the MAP
over ``(theta, c)`` is the MAP over ``theta`` of the profiled loss, whose gradient is the usual
one with ``alpha = K^-1 (z - c)`` (at ``c`` the loss is stationary in ``c``).

The posterior stores the inverse ``L^-1`` of the Cholesky factor of ``K + s2 I`` and
``alpha = K^-1 (z - c)`` (Rasmussen & Williams, Algorithm 2.1, with ``V = L^-1 K(X, X*)`` as one
matrix product); the mean is ``c + K(X*, X) alpha``. Conditioning returns a new posterior via an
O(N^2 m) block extension of ``L^-1`` with the same ``c``, standardisation and hyperparameters
(as BoTorch's ``condition_on_observations``); it never mutates, so a fantasy cannot leak into
the belief.

Shapes: ``points: (..., 2)`` metres in the domain; predictions ``(...)`` in field units.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

LENGTHSCALE_PRIOR_SCALE = math.sqrt(3.0)
NOISE_PRIOR_LOC, NOISE_PRIOR_SCALE = -4.0, 1.0
LENGTHSCALE_BOUNDS = (0.025, 100.0)  # unit-cube units
NOISE_BOUNDS = (1e-4, 10.0)  # standardised units
MIN_STD = 1e-8
GP_MEANS = ("constant", "zero")  # the prior mean: a fitted constant, or zero in standardised units
GP_BELIEFS = ("exact", "sparse")  # the belief: this module's posterior, or planners.sparse_gp's
# The MAP search: fixed starts plus screened ones, fixed only, or the warm start while it is fresh.
GP_FITS = ("screened", "fixed", "warm")


def lengthscale_prior_loc(dim: int) -> float:
    """BoTorch's dimension-scaled LogNormal location for the lengthscales."""
    return math.sqrt(2.0) + 0.5 * math.log(dim)


@dataclass(frozen=True)
class GPHyperparameters:
    """Kernel lengthscales ``(d,)`` in unit-cube units, noise variance and constant prior mean,
    both in standardised units."""

    lengthscales: tuple[float, ...]
    noise_variance: float
    constant_mean: float = 0.0

    def to_log(self) -> np.ndarray:
        """``(d + 1,)`` log lengthscales and log noise (the constant is not in log space)."""
        return np.log(np.array([*self.lengthscales, self.noise_variance]))

    @classmethod
    def from_log(cls, theta: np.ndarray, constant_mean: float = 0.0) -> "GPHyperparameters":
        values = np.exp(np.asarray(theta, dtype=float))
        return cls(tuple(float(v) for v in values[:-1]), float(values[-1]), float(constant_mean))

    @classmethod
    def prior_mode(cls, dim: int) -> "GPHyperparameters":
        """The mode of each prior, BoTorch's initial values."""
        ls = math.exp(lengthscale_prior_loc(dim) - LENGTHSCALE_PRIOR_SCALE**2)
        noise = math.exp(NOISE_PRIOR_LOC - NOISE_PRIOR_SCALE**2)
        return cls((ls,) * dim, noise)


@dataclass(frozen=True)
class Standardisation:
    """Output standardisation ``z = (y - mean) / std``; field units are those of ``y``."""

    mean: float
    std: float

    @classmethod
    def of(cls, values: np.ndarray) -> "Standardisation":
        values = np.asarray(values, dtype=float)
        std = float(values.std(ddof=1)) if values.size > 1 else 1.0
        return cls(float(values.mean()), max(std, MIN_STD))


def se_kernel(a: np.ndarray, b: np.ndarray, lengthscales: np.ndarray) -> np.ndarray:
    """ARD squared-exponential kernel between ``a: (..., Na, d)`` and ``b: (..., Nb, d)``."""
    a = a / lengthscales
    b = b / lengthscales
    # (|a|^2 + |b|^2) - 2 a.b, clipped at 0, times -0.5, exponentiated: in place in one
    # (Na, Nb) array (at N = 2,000 each temporary is 32 MB), the same operations in the same order.
    k = np.sum(a * a, axis=-1)[..., :, None] + np.sum(b * b, axis=-1)[..., None, :]
    k -= 2.0 * a @ np.swapaxes(b, -1, -2)
    np.maximum(k, 0.0, out=k)
    k *= -0.5
    return np.exp(k, out=k)


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only private copy (never a view of the caller's array)."""
    array = np.array(array, dtype=float, order="C", copy=True)
    array.setflags(write=False)
    return array


def _inverse_cholesky(matrix: np.ndarray) -> np.ndarray:
    """``L^-1`` for ``matrix = L L^T``."""
    return _inverse_lower(np.linalg.cholesky(matrix))


def _inverse_lower(chol: np.ndarray) -> np.ndarray:
    """``L^-1`` of a lower-triangular ``chol`` by LAPACK ``trtri`` (``N^3 / 3`` flops)."""
    import scipy.linalg  # loaded on first use: parsing a command line needs no LAPACK

    inverse, info = scipy.linalg.lapack.dtrtri(chol, lower=1)  # the upper triangle stays chol's: zeros
    if info != 0:
        raise np.linalg.LinAlgError(f"singular Cholesky factor (trtri info {info})")
    return inverse


class BeliefReadouts:
    """What every belief reads out the same way from its ``domain``, ``train_inputs``
    (normalised), ``observed_values``, ``hyperparameters``, ``standardisation`` and
    ``predict``: the exact posterior's and the sparse one's (:mod:`planners.sparse_gp`)."""

    @property
    def num_observations(self) -> int:
        return len(self.train_inputs)

    @property
    def train_points(self) -> np.ndarray:
        """``(N, d)`` the readings' inputs in metres."""
        lo, hi = self.domain[:, 0], self.domain[:, 1]
        return lo + self.train_inputs * (hi - lo)

    @property
    def constant_mean(self) -> float:
        """``c``, the constant prior mean in standardised units."""
        return self.hyperparameters.constant_mean

    @property
    def prior_mean(self) -> float:
        """The prior mean in field units: where the belief reverts far from every reading."""
        return self.constant_mean * self.standardisation.std + self.standardisation.mean

    @property
    def best_observed_value(self) -> float:
        """``y_best = max_i y_i``, field units."""
        return float(self.observed_values.max())

    @property
    def best_mean_at_observations(self) -> float:
        """``max_i mu(x_i)``: the posterior mean's largest value at the readings, field units."""
        return float(self.predict(self.train_points)[0].max())

    def _to_field_units(self, mean_std: np.ndarray, var_std: np.ndarray):
        """Standardised latent mean (prior constant not yet added) and variance to field units."""
        s = self.standardisation
        return (self.constant_mean + mean_std) * s.std + s.mean, var_std * s.std**2


@dataclass(frozen=True, eq=False)
class GPPosterior(BeliefReadouts):
    """An exact GP posterior; immutable (its arrays are read-only).

    Attributes:
        domain: ``(d, 2)`` bounds used to normalise inputs, metres.
        train_inputs: ``(N, d)`` normalised inputs.
        train_targets: ``(N,)`` standardised targets.
        observed_values: ``(N,)`` targets in field units, as measured.
        hyperparameters: kernel and noise.
        standardisation: frozen output standardisation.
        chol_inv: ``(N, N)`` lower-triangular ``L^-1``, ``L L^T = K + s2 I``.
        alpha: ``(N,)`` ``(K + s2 I)^-1 (z - c)``, ``c`` the constant prior mean.
    """

    domain: np.ndarray
    train_inputs: np.ndarray
    train_targets: np.ndarray
    observed_values: np.ndarray
    hyperparameters: GPHyperparameters
    standardisation: Standardisation
    chol_inv: np.ndarray
    alpha: np.ndarray
    _lengthscales: np.ndarray = field(repr=False, default=None)

    # ----------------------------------------------------------------------------------------
    # construction
    @classmethod
    def from_data(
        cls,
        domain: np.ndarray,
        points: np.ndarray,
        values: np.ndarray,
        hyperparameters: GPHyperparameters,
        standardisation: Standardisation | None = None,
        cholesky: np.ndarray | None = None,
    ) -> "GPPosterior":
        """The exact posterior on ``points: (N, d)`` metres and ``values: (N,)`` field units.

        The standardisation is computed from ``values`` unless given; the constant prior mean
        is ``hyperparameters.constant_mean``; ``cholesky``, the lower factor of ``K + s2 I``
        where the caller has it already (:func:`fit_gp`'s), with zeros above its diagonal
        (as ``np.linalg.cholesky`` and LAPACK ``potrf`` with ``clean=1`` leave it).
        """
        domain = _frozen(domain)
        values = np.asarray(values, dtype=float).reshape(-1)
        standardisation = standardisation or Standardisation.of(values)
        inputs = normalise(points, domain)
        targets = (values - standardisation.mean) / standardisation.std
        ls = np.asarray(hyperparameters.lengthscales, dtype=float)
        if cholesky is None:
            cholesky = gram_cholesky(inputs, hyperparameters)
        chol_inv = _inverse_lower(cholesky)
        alpha = chol_inv.T @ (chol_inv @ (targets - hyperparameters.constant_mean))
        return cls(
            domain, _frozen(inputs), _frozen(targets), _frozen(values), hyperparameters,
            standardisation, _frozen(chol_inv), _frozen(alpha), _frozen(ls),
        )

    def condition(self, points: np.ndarray, values: np.ndarray) -> "GPPosterior":
        """A new posterior that also conditions on ``points: (m, d)``, ``values: (m,)``.

        Same hyperparameters (constant mean included) and standardisation; ``L^-1`` is
        extended block-wise in
        O(N^2 m): with ``c = L^-1 k(X, X_new)`` and ``S = k(X_new, X_new) + s2 I - c^T c``,
        the new factor is ``[[L^-1, 0], [-S_L^-1 c^T L^-1, S_L^-1]]``.
        """
        points = np.asarray(points, dtype=float).reshape(-1, self.domain.shape[0])
        values = np.asarray(values, dtype=float).reshape(-1)
        new_inputs = normalise(points, self.domain)
        new_targets = (values - self.standardisation.mean) / self.standardisation.std
        noise = self.hyperparameters.noise_variance
        cross = self.chol_inv @ se_kernel(self.train_inputs, new_inputs, self._lengthscales)
        schur = se_kernel(new_inputs, new_inputs, self._lengthscales) + noise * np.eye(len(points))
        schur_inv = _inverse_cholesky(schur - cross.T @ cross)
        n, m = len(self.train_inputs), len(points)
        chol_inv = np.zeros((n + m, n + m))
        chol_inv[:n, :n] = self.chol_inv
        chol_inv[n:, :n] = -schur_inv @ cross.T @ self.chol_inv
        chol_inv[n:, n:] = schur_inv
        targets = np.concatenate([self.train_targets, new_targets])
        alpha = chol_inv.T @ (chol_inv @ (targets - self.hyperparameters.constant_mean))
        return GPPosterior(
            self.domain,
            _frozen(np.vstack([self.train_inputs, new_inputs])),
            _frozen(targets),
            _frozen(np.concatenate([self.observed_values, values])),
            self.hyperparameters,
            self.standardisation,
            _frozen(chol_inv),
            _frozen(alpha),
            self._lengthscales,
        )

    # ----------------------------------------------------------------------------------------
    # prediction
    @cached_property
    def _scaled_train(self) -> tuple[np.ndarray, np.ndarray]:
        """Training inputs over the lengthscales, and half their squared norms."""
        train = self.train_inputs / self._lengthscales
        return train, 0.5 * np.sum(train * train, axis=1)

    @property
    def kernel_inputs(self) -> np.ndarray:
        """``(N, d)`` the inputs the mean's weights sit on (``mean = c + k(x, X) alpha``): the
        readings' (a sparse posterior's are its inducing points)."""
        return self.train_inputs

    @property
    def mean_weights(self) -> np.ndarray:
        """``(N,)`` ``alpha``, the weights of the mean ``c + k(x, X) alpha``."""
        return self.alpha

    def predict(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent variance at ``points: (..., d)``; field units, ``(...)``."""
        points = np.asarray(points, dtype=float)
        shape = points.shape[:-1]
        query = normalise(points.reshape(-1, points.shape[-1]), self.domain)
        cross = se_kernel(query, self.train_inputs, self._lengthscales)
        mean = cross @ self.alpha
        v = cross @ self.chol_inv.T
        var = np.maximum(1.0 - np.einsum("qn,qn->q", v, v), 0.0)
        mean, var = self._to_field_units(mean, var)
        return mean.reshape(shape), var.reshape(shape)

    def fantasy_path_moments(self, via_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means and fantasy variances along a batch of paths.

        Each path ``p`` visits ``via_points[p, 0], ..., via_points[p, n-1]``; at each via-point
        the GP is conditioned on its own predicted mean (with the likelihood noise) before the
        next is scored. Conditioning on the predicted mean leaves the posterior mean unchanged,
        so only the covariance shrinks: with the joint posterior covariance ``C`` of a path's
        via-points, the variance at point ``i`` is ``C_ii`` after the rank-one noisy updates
        ``C <- C - C[:, j] C[j, :] / (C_jj + s2)`` for ``j < i``, which is the Cholesky
        factorisation of ``C + s2 I`` (one batched ``n x n`` factorisation, no loop).

        Args:
            via_points: ``(P, n, d)`` metres.

        Returns:
            ``(means (P, n), variances (P, n))``, field units.
        """
        via_points = np.asarray(via_points, dtype=float)
        num_paths, horizon, dim = via_points.shape
        query = normalise(via_points, self.domain) / self._lengthscales  # scaled inputs
        flat = query.reshape(-1, dim)
        train, train_sq = self._scaled_train
        half_d2 = 0.5 * np.sum(flat * flat, axis=1)[:, None] + train_sq - flat @ train.T
        cross = np.exp(-np.maximum(half_d2, 0.0))
        mean = (cross @ self.alpha).reshape(num_paths, horizon)
        v = times_lower_transposed(cross, self.chol_inv).reshape(num_paths, horizon, -1)
        within = query[:, :, None, :] - query[:, None, :, :]
        noise = self.hyperparameters.noise_variance
        # Joint covariance of the path's noisy fantasy readings, C + s2 I = R R^T. Sequential
        # conditioning is its Cholesky factorisation: R_ii^2 is the variance of reading i given
        # readings 0..i-1, and the latent variance is that minus s2.
        noisy = np.exp(-0.5 * np.sum(within * within, axis=-1)) - np.einsum("pik,pjk->pij", v, v)
        noisy = noisy + noise * np.eye(horizon)
        return self._to_field_units(mean, fantasy_variances(noisy, noise))


def fantasy_variances(noisy: np.ndarray, noise: float) -> np.ndarray:
    """``(P, n)`` the latent variance at each via-point of a path given the fantasy readings
    before it, from ``noisy: (P, n, n)``, the joint covariance ``C + s2 I`` of each path's noisy
    readings (standardised units): ``R_ii^2 - s2`` for ``C + s2 I = R R^T``, clipped at 0."""
    var = np.diagonal(np.linalg.cholesky(noisy), axis1=1, axis2=2) ** 2 - noise
    return np.maximum(var, 0.0)


def times_lower_transposed(matrix: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """``matrix @ lower.T`` for ``matrix: (m, N)`` and a lower-triangular ``lower: (N, N)``, by
    BLAS ``trmm`` (``m N^2`` flops, half a dense product's: the upper zeros are skipped); C order
    in, C order out, no copies of ``lower``."""
    import scipy.linalg  # loaded on first use: parsing a command line needs no LAPACK

    if matrix.shape[0] == 0 or lower.shape[0] == 0:
        return matrix @ lower.T
    # In Fortran order the transpose of ``lower`` (C order) is ``lower.T`` itself, upper
    # triangular, and ``matrix.T`` is ``(N, m)``: (matrix @ lower.T).T = lower @ matrix.T.
    product = scipy.linalg.blas.dtrmm(1.0, lower.T, np.array(matrix.T, order="F"), side=0, lower=0,
                                      trans_a=1, overwrite_b=1)
    return product.T


def gram_cholesky(inputs: np.ndarray, hyperparameters: GPHyperparameters) -> np.ndarray:
    """The lower Cholesky factor of ``K + s2 I`` on normalised ``inputs: (N, d)``."""
    ls = np.asarray(hyperparameters.lengthscales, dtype=float)
    gram = se_kernel(inputs, inputs, ls)
    gram[np.diag_indices_from(gram)] += hyperparameters.noise_variance
    return np.linalg.cholesky(gram)


def normalise(points: np.ndarray, domain: np.ndarray) -> np.ndarray:
    """Metres to unit-cube coordinates of ``domain: (d, 2)``."""
    lo, hi = domain[:, 0], domain[:, 1]
    return (np.asarray(points, dtype=float) - lo) / (hi - lo)


# --------------------------------------------------------------------------------------------
# MAP fit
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
