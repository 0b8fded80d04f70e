"""Map quality of a belief against the truth on a fixed grid: RMSE and simple regret."""

from __future__ import annotations

import numpy as np

from planners.gp import GPPosterior, normalise, se_kernel
from planners.paths import distance_to_polyline


class MapMetrics:
    """RMSE of the posterior mean and simple regret on a ``resolution^2`` grid (edges included).

    * ``rmse = sqrt(mean_g (mu(g) - f(g))^2)``, field units;
    * ``simple_regret = max_g f(g) - f(argmax_g mu(g))``, field units.

    Episodes only ever extend the training set between refits, so the grid-to-data kernel
    matrix is cached and grown by the new columns; a new hyperparameter set recomputes it. The
    posterior's mean is ``c + k(x, kernel_inputs) mean_weights`` (the readings' inputs and
    ``alpha`` for the exact belief, the inducing grid for the sparse one, whose kernel matrix
    then never grows).
    """

    def __init__(self, field, resolution: int = 100):
        self.xs, self.ys, truth = field.grid(resolution)
        gx, gy = np.meshgrid(self.xs, self.ys)
        self.points = np.stack([gx.ravel(), gy.ravel()], axis=-1)
        self.truth = truth.ravel()
        self.best_truth = float(self.truth.max())
        self._key = None
        self._inputs = np.empty((0, 2))
        self._cross = np.empty((len(self.points), 0))

    def posterior_mean(self, posterior: GPPosterior) -> np.ndarray:
        """``(resolution^2,)`` posterior mean on the grid, field units."""
        key = (posterior.hyperparameters, id(posterior.domain))
        inputs = posterior.kernel_inputs
        n, m = len(inputs), self._inputs.shape[0]
        reusable = key == self._key and m <= n and np.array_equal(inputs[:m], self._inputs)
        ls = np.asarray(posterior.hyperparameters.lengthscales)
        if not reusable:
            self._key, m = key, 0
            self._grid_inputs = normalise(self.points, posterior.domain)
            self._cross = np.empty((len(self.points), max(2 * n, 64)))
        if n > self._cross.shape[1]:
            grown = np.empty((len(self.points), 2 * n))
            grown[:, :m] = self._cross[:, :m]
            self._cross = grown
        if n > m:
            self._cross[:, m:n] = se_kernel(self._grid_inputs, inputs[m:n], ls)
        self._inputs = np.array(inputs)
        s = posterior.standardisation
        return (posterior.constant_mean + self._cross[:, :n] @ posterior.mean_weights) * s.std + s.mean

    def as_image(self, mean: np.ndarray) -> np.ndarray:
        """A grid mean ``(resolution^2,)`` as ``(resolution, resolution)``, rows along y
        (:attr:`ys`), columns along x (:attr:`xs`)."""
        return mean.reshape(len(self.ys), len(self.xs))

    def evaluate(self, posterior: GPPosterior) -> tuple[float, float]:
        """``(rmse, simple_regret)`` of ``posterior``."""
        return self.scores(self.posterior_mean(posterior))

    def scores(self, mean: np.ndarray) -> tuple[float, float]:
        """``(rmse, simple_regret)`` of a posterior mean ``(resolution^2,)`` on the grid."""
        rmse = float(np.sqrt(np.mean((mean - self.truth) ** 2)))
        regret = self.best_truth - float(self.truth[np.argmax(mean)])
        return rmse, regret


def tracking_error(planned: np.ndarray, driven: np.ndarray) -> dict:
    """How far the path driven in one step, ``driven (M, 2)``, strayed from the planned
    segment ``planned (K, 2)``, metres: the largest and the mean cross-track distance of the
    driven poses from the planned polyline, and the distance from where the rover stopped to
    the planned segment's end."""
    cross = distance_to_polyline(driven, planned)
    return {"cross_track_max_m": float(cross.max()), "cross_track_mean_m": float(cross.mean()),
            "end_error_m": float(np.linalg.norm(np.asarray(driven)[-1] - np.asarray(planned)[-1]))}
