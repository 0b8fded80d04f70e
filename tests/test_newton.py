"""The batched trust-region Newton method: its steps against their closed forms, its minima
against scipy's, feasibility by rejection, and starts that do not disturb each other."""

import numpy as np
import pytest
import scipy.optimize

from planners.newton import ConvexModel, minimise


def random_symmetric(rng, k, d, definite):
    a = rng.normal(size=(k, d, d))
    h = a @ a.transpose(0, 2, 1) + (0.5 * np.eye(d) if definite else 0.0)
    if not definite:
        h -= 2.0 * np.eye(d)  # some negative eigenvalues
    return h


def test_an_unconstrained_positive_definite_step_is_the_newton_step():
    rng = np.random.default_rng(0)
    h, g = random_symmetric(rng, 5, 4, True), rng.normal(size=(5, 4))
    step, predicted = ConvexModel(g, h, np.ones((5, 4), bool)).step(np.full(5, 1e9))
    newton = -np.linalg.solve(h, g[..., None])[..., 0]
    np.testing.assert_allclose(step, newton, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(predicted, -(np.sum(g * step, 1) + 0.5 * np.einsum("ki,kij,kj->k", step, h, step)),
                               rtol=1e-10)


@pytest.mark.parametrize("definite", (True, False))
def test_a_step_outside_the_radius_solves_the_shifted_system_on_the_sphere(definite):
    """(|H| + nu I) s = -g with ||s|| = radius and nu > 0: the trust-region solution of the
    convexified model, found independently by a root-finder on nu."""
    rng = np.random.default_rng(1)
    h, g = random_symmetric(rng, 6, 5, definite), rng.normal(size=(6, 5))
    radius = np.full(6, 0.05)
    step, predicted = ConvexModel(g, h, np.ones((6, 5), bool)).step(radius)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), radius, rtol=1e-9)
    for k in range(6):
        w, q = np.linalg.eigh(h[k])
        absolute = q @ np.diag(np.abs(w)) @ q.T
        nu = scipy.optimize.brentq(
            lambda v: np.linalg.norm(np.linalg.solve(absolute + v * np.eye(5), g[k])) - radius[k], 0.0, 1e6, xtol=1e-14)
        np.testing.assert_allclose(step[k], -np.linalg.solve(absolute + nu * np.eye(5), g[k]), rtol=1e-6, atol=1e-12)
    assert np.all(predicted > 0)


def test_negative_curvature_gives_a_descent_step_and_held_variables_stay():
    g = np.array([[1e-3, 1.0, 0.0]])
    h = np.array([[[-4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]])  # a saddle in x0
    step, predicted = ConvexModel(g, h, np.array([[True, True, True]])).step(np.array([10.0]))
    np.testing.assert_allclose(step, [[-1e-3 / 4.0, -1.0, 0.0]], rtol=1e-12)  # |H|^-1: down the saddle
    assert predicted[0] > 0 and np.sum(g * step) < 0
    held, _ = ConvexModel(g, h, np.array([[True, False, True]])).step(np.array([10.0]))
    assert held[0, 1] == 0.0 and held[0, 0] == pytest.approx(-1e-3 / 4.0, rel=1e-12)


def rosenbrock(x):
    a, b = x[:, 0], x[:, 1]
    value = (1 - a) ** 2 + 100 * (b - a**2) ** 2
    gradient = np.stack([-2 * (1 - a) - 400 * a * (b - a**2), 200 * (b - a**2)], axis=1)
    hessian = np.zeros((len(x), 2, 2))
    hessian[:, 0, 0] = 2 - 400 * (b - a**2) + 800 * a**2
    hessian[:, 0, 1] = hessian[:, 1, 0] = -400 * a
    hessian[:, 1, 1] = 200
    return value, gradient, hessian


def always_feasible(x):
    return rosenbrock(x)[0], np.ones(len(x), bool)


@pytest.mark.parametrize("upper", ([2.0, 2.0], [0.5, 2.0]))
def test_it_finds_scipys_box_constrained_minimum_of_rosenbrock(upper):
    lower, upper = np.array([-2.0, -1.0]), np.array(upper)
    x0 = np.array([[-1.2, 1.0], [1.8, -0.5], [0.0, 0.0]])
    result = minimise(rosenbrock, always_feasible, x0, lower, upper, max_iter=200, radius=0.5)
    for start, found in zip(x0, result.x):
        reference = scipy.optimize.minimize(lambda v: rosenbrock(v[None])[0][0], start, method="L-BFGS-B",
                                            jac=lambda v: rosenbrock(v[None])[1][0],
                                            bounds=list(zip(lower, upper)), options={"ftol": 1e-15, "gtol": 1e-12})
        np.testing.assert_allclose(found, reference.x, atol=1e-5)
    assert np.all(result.accepted > 0)


def test_iterates_stay_feasible_and_each_accepted_step_lowers_the_merit():
    """A disc of radius 0.8 about the origin, enforced by rejection only: every accepted point
    is inside it, the merit never rises, and the start outside it never moves."""
    def merit(x):
        return rosenbrock(x)[0], np.sum(x**2, axis=1) <= 0.8**2

    x0 = np.array([[-0.5, 0.3], [0.1, -0.6], [1.5, 1.5]])
    values = []
    for iterations in range(1, 25):
        values.append(minimise(rosenbrock, merit, x0, np.full(2, -2.0), np.full(2, 2.0), iterations).value)
    result = minimise(rosenbrock, merit, x0, np.full(2, -2.0), np.full(2, 2.0), 25)
    assert np.all(np.diff(np.array(values), axis=0) <= 0)
    assert np.all(np.sum(result.x[:2] ** 2, axis=1) <= 0.8**2)
    np.testing.assert_array_equal(result.x[2], x0[2])
    assert result.accepted[2] == 0
    # the constrained minimum lies on the circle, toward (1, 1)
    assert np.linalg.norm(result.x[0]) == pytest.approx(0.8, abs=2e-3) and result.x[0, 0] > 0.5


def test_each_start_takes_the_same_steps_alone_as_in_a_batch():
    x0 = np.array([[-1.2, 1.0], [1.8, -0.5], [0.3, 0.9], [-0.4, -0.8]])
    lower, upper = np.full(2, -2.0), np.full(2, 2.0)
    together = minimise(rosenbrock, always_feasible, x0, lower, upper, max_iter=6)
    for k in range(len(x0)):
        alone = minimise(rosenbrock, always_feasible, x0[k:k + 1], lower, upper, max_iter=6)
        np.testing.assert_allclose(alone.x[0], together.x[k], rtol=1e-13, atol=1e-15)
        assert alone.accepted[0] == together.accepted[k]


def test_a_flat_model_steps_down_the_gradient_to_its_radius_and_reaches_the_box():
    """A linear objective has a zero Hessian: each step goes 2 m (the first radius) straight
    down the gradient, then the radius doubles, until the box holds the start at its corner."""
    slope = np.array([3.0, 4.0])  # |slope| = 5: a 2 m step is -(1.2, 1.6)

    def linear(x):
        return x @ slope, np.tile(slope, (len(x), 1)), np.zeros((len(x), 2, 2))

    lower, upper = np.zeros(2), np.full(2, 10.0)
    one = minimise(linear, lambda x: (x @ slope, np.ones(len(x), dtype=bool)), np.array([[6.0, 8.0]]), lower,
                   upper, max_iter=1, trials=1)
    np.testing.assert_allclose(one.x, [[6.0 - 1.2, 8.0 - 1.6]], rtol=0, atol=1e-9)
    done = minimise(linear, lambda x: (x @ slope, np.ones(len(x), dtype=bool)), np.array([[6.0, 8.0]]), lower,
                    upper, max_iter=12)
    np.testing.assert_allclose(done.x, [[0.0, 0.0]], rtol=0, atol=1e-9)
