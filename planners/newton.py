"""A batched trust-region Newton method for many small, independent, box-bounded problems.

The CasADi planners refine ``K`` starts of a ``d = 2n`` dimensional problem each cycle (``d`` at
most 16). IPOPT solves them one at a time and spends about 1.4 ms a solve on its own set-up and
bookkeeping, more than the derivatives cost; here all ``K`` starts take one step together: one
batched call for the model (value, gradient, exact Hessian at every iterate), one batched call
for the true objective at every trial point, and small dense linear algebra in numpy.

Each iteration, per start:

* the model is the second-order Taylor expansion with the Hessian's eigenvalues replaced by
  their absolute values (floored), so it is convex and a saddle or a ridge gives a descent
  step along its negative curvature (the "saddle-free" Newton step);
* variables at a bound of the box whose gradient pushes outward are held there;
* the step minimises the model within a ball of the trust radius (the Levenberg shift found by
  Newton's method on the secular equation in the eigenbasis);
* the trial point is accepted only if ``merit`` calls it feasible and it lowers ``merit`` by
  at least ``ACCEPT`` of the predicted decrease; otherwise the radius shrinks and the start
  tries again, up to ``trials`` times, with the same model. Accepted steps that reach the
  radius with a good prediction double it.

The constraints other than the box are never linearised: they are enforced by rejection, so
every accepted iterate is feasible by the caller's own check. A start that begins infeasible
stays where it is (the caller restores starts first, see
:func:`planners.trajectory.shrink_to_feasible`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

ACCEPT = 0.05  # the least actual / predicted decrease that accepts a step
GROW = 0.75  # a step at the radius with at least this ratio doubles the radius
SHRINK = 0.25  # a rejected step's radius, as a fraction of its length
EIGENVALUE_FLOOR = 1e-8  # relative to each model's largest |eigenvalue|
ABSOLUTE_FLOOR = 1e-12  # and at least this: a flat model (a linear objective) steps to its radius
SHIFT_ITERATIONS = 12  # Newton steps on the secular equation


@dataclass(frozen=True)
class NewtonResult:
    """``x (K, d)`` the last accepted iterates, ``value (K,)`` their merit, ``accepted (K,)``
    how many steps each start took, ``iterations`` the model evaluations made."""

    x: np.ndarray
    value: np.ndarray
    accepted: np.ndarray
    iterations: int


class ConvexModel:
    """The convexified quadratic models of ``K`` starts, decomposed once for any radius.

    ``gradient (K, d)``, ``hessian (K, d, d)`` symmetric, ``free (K, d)`` the variables that
    may move (the others are held: their rows and columns are dropped). The Hessian's
    eigenvalues are taken in absolute value and floored at ``EIGENVALUE_FLOOR`` of the largest.
    """

    def __init__(self, gradient: np.ndarray, hessian: np.ndarray, free: np.ndarray):
        g = np.where(free, gradient, 0.0)
        h = np.where(free[:, :, None] & free[:, None, :], hessian, 0.0)
        h = h + np.where(free, 0.0, 1.0)[:, :, None] * np.eye(h.shape[-1])  # a unit, unused row
        eigenvalues, self.vectors = np.linalg.eigh(h)
        magnitude = np.abs(eigenvalues)
        self.magnitude = np.maximum(magnitude, np.maximum(
            EIGENVALUE_FLOOR * magnitude.max(axis=1, keepdims=True), ABSOLUTE_FLOOR))
        self.g_eigen = np.einsum("kji,kj->ki", self.vectors, g)
        self.free = free

    def step(self, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each start's step ``(K, d)``, ``-(|H| + nu I)^-1 g`` with the least ``nu >= 0`` that
        keeps it within ``radius (K,)``, and the model's predicted decrease ``(K,)``.

        ``nu`` solves ``1 / ||s(nu)|| = 1 / radius`` by Newton's method from 0, which for a
        positive definite model rises monotonically to the root (Moré and Sorensen, 1983).
        """
        g2, lam = self.g_eigen**2, self.magnitude
        shift = np.zeros(len(lam))
        for _ in range(SHIFT_ITERATIONS):
            inverse = 1.0 / (lam + shift[:, None])
            norm = np.sqrt(np.sum(g2 * inverse**2, axis=1))
            outside = norm > radius  # only there is phi < 0, and norm > 0
            norm = np.where(outside, norm, 1.0)
            phi = 1.0 / norm - 1.0 / radius
            slope = np.sum(g2 * inverse**3, axis=1) / norm**3
            shift = np.where(outside, shift - phi / np.where(outside, slope, 1.0), shift)
        step_eigen = -self.g_eigen / (lam + shift[:, None])
        step = np.where(self.free, np.einsum("kij,kj->ki", self.vectors, step_eigen), 0.0)
        predicted = -(np.einsum("ki,ki->k", self.g_eigen, step_eigen)
                      + 0.5 * np.einsum("ki,ki->k", lam * step_eigen, step_eigen))
        return step, predicted


def minimise(model: Callable, merit: Callable, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             max_iter: int, trials: int = 3, radius: float = 2.0, gradient_tol: float = 1e-9) -> NewtonResult:
    """Minimise ``K`` independent problems from ``x0 (K, d)`` within ``[lower, upper] (d,)``.

    Args:
        model: ``X (K, d) -> (value (K,), gradient (K, d), hessian (K, d, d))``, the smooth
            objective the steps are planned on.
        merit: ``X (K, d) -> (value (K,), feasible (K,) bool)``, the objective and the check
            that accept or reject a step (it may differ from ``model`` by a smoothing).
        max_iter: model evaluations, at most; it stops earlier when every start's projected
            gradient is below ``gradient_tol``.
        trials: trial points per start and model evaluation.
        radius: the first trust radius, in the units of ``x``.
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    value, feasible = merit(x)
    value = np.asarray(value, dtype=float)
    radii = np.full(len(x), float(radius))
    accepted = np.zeros(len(x), dtype=int)
    active = np.asarray(feasible, dtype=bool).copy()
    iterations = 0
    for _ in range(max_iter):
        if not active.any():
            break
        _, gradient, hessian = model(x)
        iterations += 1
        at_lower, at_upper = x <= lower, x >= upper
        free = ~((at_lower & (gradient > 0)) | (at_upper & (gradient < 0)))
        projected = np.linalg.norm(np.where(free, gradient, 0.0), axis=1)
        active &= projected > gradient_tol
        pending = active.copy()
        quadratic = ConvexModel(gradient, hessian, free)
        for _ in range(trials):
            if not pending.any():
                break
            step, predicted = quadratic.step(radii)
            usable = pending & np.isfinite(step).all(axis=1)  # a degenerate model's step is rejected
            trial = np.clip(x + np.where(usable[:, None], step, 0.0), lower, upper)
            step = trial - x
            trial_value, trial_feasible = merit(trial)
            gain = value - trial_value
            ratio = gain / np.where(predicted > 0, predicted, np.inf)
            # A rounding-level gain comes with a step under ~2 µm: accepting it or not leaves the plan unchanged.
            ok = pending & np.asarray(trial_feasible, dtype=bool) & (gain > 0) & (ratio >= ACCEPT)
            step_length = np.linalg.norm(step, axis=1)
            grow = ok & (ratio >= GROW) & (step_length >= 0.9 * radii)
            shrink = pending & ~ok
            radii = np.where(grow, 2.0 * radii, radii)
            radii = np.where(shrink, SHRINK * np.maximum(np.minimum(radii, step_length), 1e-12), radii)
            x = np.where(ok[:, None], trial, x)
            value = np.where(ok, trial_value, value)
            accepted += ok
            pending &= ~ok
    return NewtonResult(x=x, value=value, accepted=accepted, iterations=iterations)
