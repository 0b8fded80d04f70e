"""The GP belief over the hidden field: an immutable posterior and its fantasies (its MAP fit is
:mod:`planners.gp_fit`).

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
        where the caller has it already (:func:`planners.gp_fit.fit_gp`'s), with zeros above its diagonal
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
