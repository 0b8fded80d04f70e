"""The sparse belief (``--gp sparse``): a FITC posterior on a grid of M inducing points.

The model is :mod:`planners.gp`'s (normalised inputs, standardised outputs, constant prior mean
``c``, ARD squared-exponential kernel of unit signal variance, Gaussian noise ``s2``) with the
latent field approximated through its values ``u`` at M inducing inputs ``Z``, a
``sqrt(M) x sqrt(M)`` grid over the unit square (edges included). In whitened coordinates
``v = L_uu^-1 u ~ N(0, I)`` (``L_uu L_uu^T = K_uu + jitter I``) the field is

    ``f(x) = c + a(x)^T v + r(x)``,  ``a(x) = L_uu^-1 k(Z, x)``,
    ``r(x) ~ N(0, 1 - |a(x)|^2)``, independent between points (FITC: Snelson & Ghahramani 2006),

and a reading is ``y = f(x) + e``, ``e ~ N(0, s2)``. The posterior over ``v`` is Gaussian with
precision ``B = I + A Lambda^-1 A^T`` and mean ``B^-1 A Lambda^-1 (z - c)``, where
``A = [a(x_1) .. a(x_N)]`` and ``Lambda = diag(1 - |a(x_i)|^2 + s2)``. At a point the
prediction is ``mean = c + a^T m_v`` and latent variance ``1 - |a|^2 + a^T B^-1 a`` (far from
the grid it reverts to the prior; between grid nodes the residual ``1 - |a|^2`` keeps it from
collapsing). Between two distinct points the covariance is ``a_i^T B^-1 a_j``: the fantasy path
(:meth:`SparseGPPosterior.fantasy_path_moments`) is the same Cholesky factorisation of the
noisy joint covariance of a path's readings as the exact posterior's. Conditioning on readings
adds their rank-m term to ``B`` and ``b = A Lambda^-1 (z - c)``; it costs O(M^2 m + M^3),
independent of N, and returns a new posterior.

Hyperparameters (:func:`fit_sparse_gp`): the exact MAP fit (:func:`planners.gp_fit.fit_gp`, the
same priors, starts and warm starts) on at most :data:`FIT_READINGS` of the readings, evenly
spaced in the order they were taken; that fit's standardisation (of the readings it saw) is the
belief's. Prediction at a point costs O(M^2), whatever N.

Shapes: ``points: (..., 2)`` metres in the domain; predictions ``(...)`` in field units.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .gp import (BeliefReadouts, GPHyperparameters, Standardisation, _frozen, _inverse_cholesky, fantasy_variances,
                 normalise, se_kernel, times_lower_transposed)
from .gp_fit import FitResult, fit_gp, stale_by_growth

FIT_READINGS = 500  # the readings the hyperparameters are MAP-fitted on, at most
JITTER = 1e-6  # added to K_uu's diagonal (unit signal variance): grid nodes closer than a lengthscale
MIN_INDUCING_SIDE, MAX_INDUCING_SIDE = 2, 50  # the grid's nodes a side: 4 to 2,500 inducing points


def inducing_grid(points: int, dim: int = 2) -> np.ndarray:
    """``(points, dim)`` the inducing inputs: a ``side^dim`` grid over the unit cube, edges
    included (``points`` must be ``side^dim``)."""
    side = round(points ** (1.0 / dim))
    if side**dim != points:
        raise ValueError(f"inducing points {points}: not a square number (a grid of side x side)")
    axes = np.meshgrid(*[np.linspace(0.0, 1.0, side)] * dim, indexing="xy")
    return np.stack([a.ravel() for a in axes], axis=-1)


@dataclass(frozen=True, eq=False)
class SparseGPPosterior(BeliefReadouts):
    """A FITC posterior on a grid of inducing points; immutable (its arrays are read-only).

    Attributes:
        domain: ``(d, 2)`` bounds used to normalise inputs, metres.
        inducing_inputs: ``(M, d)`` normalised inducing inputs.
        train_inputs: ``(N, d)`` normalised inputs of the readings.
        observed_values: ``(N,)`` readings in field units.
        hyperparameters: kernel and noise (as the exact posterior's).
        standardisation: frozen output standardisation.
        chol_uu_inv: ``(M, M)`` lower-triangular ``L_uu^-1``.
        precision: ``(M, M)`` ``B = I + A Lambda^-1 A^T``.
        projected: ``(M,)`` ``b = A Lambda^-1 (z - c)``.
    """

    domain: np.ndarray
    inducing_inputs: np.ndarray
    train_inputs: np.ndarray
    observed_values: np.ndarray
    hyperparameters: GPHyperparameters
    standardisation: Standardisation
    chol_uu_inv: np.ndarray
    precision: np.ndarray
    projected: np.ndarray

    @classmethod
    def from_data(cls, domain: np.ndarray, points: np.ndarray, values: np.ndarray,
                  hyperparameters: GPHyperparameters, standardisation: Standardisation | None = None,
                  inducing_points: int = 400) -> "SparseGPPosterior":
        """The FITC posterior on ``points: (N, d)`` metres and ``values: (N,)`` field units, with
        ``inducing_points`` (a square number) on a grid over ``domain``."""
        domain = _frozen(domain)
        values = np.asarray(values, dtype=float).reshape(-1)
        standardisation = standardisation or Standardisation.of(values)
        inducing = inducing_grid(inducing_points, domain.shape[0])
        ls = np.asarray(hyperparameters.lengthscales, dtype=float)
        chol_uu_inv = _inverse_cholesky(se_kernel(inducing, inducing, ls) + JITTER * np.eye(len(inducing)))
        empty = cls(domain, _frozen(inducing), _frozen(np.empty((0, domain.shape[0]))), _frozen(np.empty(0)),
                    hyperparameters, standardisation, _frozen(chol_uu_inv), _frozen(np.eye(len(inducing))),
                    _frozen(np.zeros(len(inducing))))
        return empty.condition(points, values)

    def condition(self, points: np.ndarray, values: np.ndarray) -> "SparseGPPosterior":
        """A new posterior that also conditions on ``points: (m, d)``, ``values: (m,)``: same
        hyperparameters and standardisation, ``B`` and ``b`` plus the readings' terms."""
        points = np.asarray(points, dtype=float).reshape(-1, self.domain.shape[0])
        values = np.asarray(values, dtype=float).reshape(-1)
        inputs = normalise(points, self.domain)
        targets = (values - self.standardisation.mean) / self.standardisation.std
        a = self._whitened(inputs)  # (m, M)
        scale = 1.0 / (np.maximum(1.0 - np.einsum("mk,mk->m", a, a), 0.0) + self.hyperparameters.noise_variance)
        precision = self.precision + (a.T * scale) @ a
        projected = self.projected + a.T @ (scale * (targets - self.constant_mean))
        return dataclasses.replace(
            self, train_inputs=_frozen(np.vstack([self.train_inputs, inputs])),
            observed_values=_frozen(np.concatenate([self.observed_values, values])),
            precision=_frozen(0.5 * (precision + precision.T)), projected=_frozen(projected))

    # ----------------------------------------------------------------------------------------
    # the posterior over the whitened inducing values
    @cached_property
    def _lengthscales(self) -> np.ndarray:
        return np.asarray(self.hyperparameters.lengthscales, dtype=float)

    @cached_property
    def _precision_chol_inv(self) -> np.ndarray:
        """``L_B^-1`` for ``B = L_B L_B^T``."""
        return _frozen(_inverse_cholesky(self.precision))

    @cached_property
    def _covariance_factor(self) -> np.ndarray:
        """``(M, M)`` lower-triangular ``P = L_B^-1 L_uu^-1``: ``a^T B^-1 a = |P k(Z, x)|^2``."""
        return _frozen(self._precision_chol_inv @ self.chol_uu_inv)

    @cached_property
    def mean_weights(self) -> np.ndarray:
        """``(M,)`` weights ``w`` of the mean ``c + k(x, Z) w`` (``w = L_uu^-T B^-1 b``)."""
        whitened_mean = self._precision_chol_inv.T @ (self._precision_chol_inv @ self.projected)
        return _frozen(self.chol_uu_inv.T @ whitened_mean)

    @property
    def kernel_inputs(self) -> np.ndarray:
        """``(M, d)`` the inputs the mean's weights sit on: the inducing grid."""
        return self.inducing_inputs

    def _whitened(self, inputs: np.ndarray) -> np.ndarray:
        """``(m, M)`` rows ``a(x)^T = (L_uu^-1 k(Z, x))^T`` at normalised ``inputs: (m, d)``."""
        return times_lower_transposed(se_kernel(inputs, self.inducing_inputs, self._lengthscales), self.chol_uu_inv)

    @property
    def num_inducing(self) -> int:
        return len(self.inducing_inputs)

    def _moments(self, inputs: np.ndarray):
        """Standardised mean (without ``c``), ``a`` rows ``(m, M)`` and ``P k`` rows ``(m, M)``."""
        cross = se_kernel(inputs, self.inducing_inputs, self._lengthscales)
        return (cross @ self.mean_weights, times_lower_transposed(cross, self.chol_uu_inv),
                times_lower_transposed(cross, self._covariance_factor))

    def predict(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent variance at ``points: (..., d)``; field units, ``(...)``."""
        points = np.asarray(points, dtype=float)
        shape = points.shape[:-1]
        mean, a, pk = self._moments(normalise(points.reshape(-1, points.shape[-1]), self.domain))
        var = np.maximum(1.0 - np.einsum("qm,qm->q", a, a), 0.0) + np.einsum("qm,qm->q", pk, pk)
        mean, var = self._to_field_units(mean, var)
        return mean.reshape(shape), var.reshape(shape)

    def fantasy_path_moments(self, via_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means ``(P, n)`` and fantasy variances ``(P, n)`` (field units) along a batch of
        paths ``via_points: (P, n, d)`` metres, as
        :meth:`planners.gp.GPPosterior.fantasy_path_moments`: the Cholesky factorisation of the
        noisy joint covariance of each path's fantasy readings (:func:`planners.gp.fantasy_variances`),
        here ``C_ij = a_i^T B^-1 a_j + [i = j] (1 - |a_i|^2)``."""
        via_points = np.asarray(via_points, dtype=float)
        num_paths, horizon, dim = via_points.shape
        mean, a, pk = self._moments(normalise(via_points.reshape(-1, dim), self.domain))
        residual = np.maximum(1.0 - np.einsum("qm,qm->q", a, a), 0.0).reshape(num_paths, horizon)
        pk = pk.reshape(num_paths, horizon, -1)
        noise = self.hyperparameters.noise_variance
        noisy = np.einsum("pik,pjk->pij", pk, pk)
        noisy += (residual[:, :, None] + noise) * np.eye(horizon)
        return self._to_field_units(mean.reshape(num_paths, horizon), fantasy_variances(noisy, noise))


def fit_readings(readings: int) -> np.ndarray:
    """The indices of the readings the hyperparameters are fitted on: all of them up to
    :data:`FIT_READINGS`, else that many evenly spaced from the first to the last."""
    if readings <= FIT_READINGS:
        return np.arange(readings)
    return np.unique(np.round(np.linspace(0, readings - 1, FIT_READINGS)).astype(int))


def fit_sparse_gp(domain: np.ndarray, points: np.ndarray, values: np.ndarray, *, inducing_points: int = 400,
                  **fit_options) -> FitResult:
    """MAP-fit the hyperparameters on :func:`fit_readings` of ``points: (N, d)`` metres,
    ``values: (N,)`` field units (:func:`planners.gp_fit.fit_gp` with ``fit_options``), and return
    the sparse posterior on all of them with the fit's standardisation; the result's ``loss``
    and ``nfev`` are the fit's, on its ``fit_readings`` readings. With ``starts="warm"`` the
    warm start's staleness by growth (:func:`planners.gp_fit.stale_by_growth`) counts all N."""
    points = np.asarray(points, dtype=float)
    values = np.asarray(values, dtype=float)
    chosen = fit_readings(len(values))
    # ``screened_readings`` counts all the readings the last screened search's belief held: the
    # warm start is stale once they have doubled, though the fit sees at most FIT_READINGS.
    screened = fit_options.pop("screened_readings", None)
    if not stale_by_growth(len(values), screened):
        screened = len(chosen)  # fresh by growth: the fit's own test, on its readings, agrees
    else:
        screened = None
    fit = fit_gp(domain, points[chosen], values[chosen], screened_readings=screened, **fit_options)
    exact = fit.posterior
    posterior = SparseGPPosterior.from_data(domain, points, values, exact.hyperparameters, exact.standardisation,
                                            inducing_points)
    return dataclasses.replace(fit, posterior=posterior, fit_readings=len(chosen))


def inducing_side_allowed(points: int) -> bool:
    """Whether ``points`` inducing points make a grid this module builds: a square of
    :data:`MIN_INDUCING_SIDE` to :data:`MAX_INDUCING_SIDE` a side."""
    side = math.isqrt(points) if points > 0 else 0
    return side * side == points and MIN_INDUCING_SIDE <= side <= MAX_INDUCING_SIDE
