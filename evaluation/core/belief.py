"""The mission's belief: the GP over the field and its update rule (:class:`Belief`: condition
on each reading, refit on the schedule ``refit_every`` / ``refit_growth`` with the configured
fit, exact or sparse), and what a fit records (:func:`fit_record`)."""

from __future__ import annotations

import numpy as np

from planners import fit_gp
from planners.sparse_gp import fit_sparse_gp

from .config import EpisodeConfig


class Belief:
    """The GP belief over the field and its update rule: the readings so far (``samples``, as
    the results record them), the posterior, and a refit every ``refit_every`` readings
    (with ``refit_growth``, once the readings have also grown by that fraction; between refits
    the posterior is conditioned in closed form)."""

    def __init__(self, config: EpisodeConfig, domain: np.ndarray, points: list, values: list):
        self.config, self.domain = config, domain
        self.fixed_noise = config.sensor_noise_std**2 if config.fixed_noise else None
        self.team = config.rovers > 1  # a team's samples say which rover read them, and when
        self.samples = [{"x": p[0], "y": p[1], "value": v, "path_length": 0.0, "initial": True}
                        for p, v in zip(points, values)]
        if self.team:
            for sample in self.samples:
                sample.update(rover=None, mission_time=0.0)
        self.screened_readings = None  # the readings the last screened MAP search saw (gp_fit "warm")
        self.initial_fit = self.last_fit = self._fit(np.array(points), np.array(values), warm_start=None)
        self.posterior = self.initial_fit.posterior
        self.since_fit, self.refits = 0, 1

    def _fit(self, points, values, warm_start):
        """The MAP fit and its posterior: exact, or (``gp = "sparse"``) the sparse belief's."""
        options = dict(fixed_noise_variance=self.fixed_noise, warm_start=warm_start, mean=self.config.gp_mean,
                       starts=self.config.gp_fit, screened_readings=self.screened_readings)
        if self.config.gp == "sparse":
            fit = fit_sparse_gp(self.domain, points, values, inducing_points=self.config.inducing_points, **options)
        else:
            fit = fit_gp(self.domain, points, values, **options)
        if fit.screened:
            self.screened_readings = len(values)
        return fit

    def refit_due(self) -> bool:
        """Whether the reading just taken triggers a refit: ``refit_every`` readings since the
        last, and (``refit_growth`` g > 0) at least ``(1 + g)`` times the readings it saw."""
        if self.since_fit < self.config.refit_every:
            return False
        fitted = self.last_fit.posterior.num_observations
        return len(self.samples) >= (1.0 + self.config.refit_growth) * fitted

    @property
    def best_value(self) -> float:
        """``y_best`` for the objectives, as the ``y_best`` setting says."""
        if self.config.y_best == "reading":
            return self.posterior.best_observed_value
        return self.posterior.best_mean_at_observations

    def add(self, where: np.ndarray, value: float, traveled: float, rover: int = 0,
            mission_time: float = 0.0) -> dict | None:
        """Take rover ``rover``'s reading ``value`` at ``where (2,)`` m, the team having spent
        ``traveled`` m, at ``mission_time`` s; returns the refit's record if this reading
        triggered one, else None."""
        self.samples.append({"x": float(where[0]), "y": float(where[1]), "value": value,
                             "path_length": traveled, "initial": False})
        if self.team:
            self.samples[-1].update(rover=rover, mission_time=mission_time)
        self.since_fit += 1
        if not self.refit_due():
            self.posterior = self.posterior.condition(where[None], np.array([value]))
            return None
        points = np.array([[s["x"], s["y"]] for s in self.samples])
        values = np.array([s["value"] for s in self.samples])
        self.last_fit = self._fit(points, values, warm_start=self.posterior.hyperparameters)
        self.posterior, self.since_fit, self.refits = self.last_fit.posterior, 0, self.refits + 1
        return fit_record(self.last_fit, self.config.gp_fit == "warm")

    def summary(self) -> dict:
        """The final GP, as the results' ``final_gp``."""
        hyper, stdz = self.posterior.hyperparameters, self.posterior.standardisation
        return {"lengthscales": list(hyper.lengthscales), "noise_variance": hyper.noise_variance,
                "y_mean": stdz.mean, "y_std": stdz.std, "domain": self.domain.tolist(), "refits": self.refits,
                "constant_mean": hyper.constant_mean, "prior_mean": self.posterior.prior_mean,
                "initial_fit": fit_record(self.initial_fit, self.config.gp_fit == "warm"),
                "last_fit": fit_record(self.last_fit, self.config.gp_fit == "warm"),
                **({"inducing_points": self.posterior.num_inducing,
                    "fit_readings": self.last_fit.fit_readings} if self.config.gp == "sparse" else {})}


def fit_record(fit, warm: bool = False) -> dict:
    """A refit as the results record it: its MAP loss, the readings it saw, its constant mean
    (standardised units) and the hyperparameters that ended on a bound; with ``gp_fit = "warm"``
    (``warm``) also whether it ran the screened search (the warm start was stale); the sparse
    belief's also ``fit_readings``, the readings its MAP loss and evaluations are of."""
    record = {"num_observations": fit.posterior.num_observations, "loss": fit.loss,
              "constant_mean": fit.posterior.constant_mean, "at_bounds": list(fit.at_bounds)}
    if warm:
        record["screened"] = fit.screened
    if fit.fit_readings is not None:
        record["fit_readings"] = fit.fit_readings
    return record


def finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None
