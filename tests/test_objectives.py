"""Objectives against their formulas at hand-computed points."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from planners.objectives import (
    EFE,
    OBJECTIVES,
    AdaptiveEFE,
    ExpectedImprovement,
    MutualInformation,
    ObjectiveState,
    PosteriorVariance,
    UpperConfidenceBound,
    efe_score,
    logistic_tau2,
    make_objective,
)

# The hand-worked point: mu = 1, s^2 = 0.5, y_best = 0.8, sigma_n = 0.3.
STATE = ObjectiveState(best_value=0.8, progress=0.0, sensor_noise_std=0.3)
MU, VAR = 1.0, 0.5
# 0.5 ln(1 + 0.5 / 0.09) = 0.5 ln(59 / 9) = 0.5 (4.0775374439 - 2.1972245773) = 0.9401564333
EPISTEMIC = 0.9401564332847501


def test_efe_at_hand_computed_point():
    # y* = 0.8 + 0.1 = 0.9; pragmatic = -((1 - 0.9)^2 + 0.5) / (2 * 7) = -0.51 / 14 = -0.0364285714
    # EFE = -0.0364285714 + 0.9401564333 = 0.9037278619
    value = EFE(tau2=7.0, kappa=0.1)(MU, VAR, STATE)
    assert value == pytest.approx(0.9037278618561786, abs=1e-12)
    assert value == pytest.approx(-0.51 / 14.0 + EPISTEMIC, abs=1e-12)


def test_efe_defaults_are_tau2_7_and_kappa_0_1():
    assert EFE()(MU, VAR, STATE) == pytest.approx(0.9037278618561786, abs=1e-12)


def test_efe_score_is_vectorised_elementwise():
    rng = np.random.default_rng(0)
    mean, var = rng.normal(size=(4, 3)), rng.uniform(0.01, 2.0, size=(4, 3))
    out = efe_score(mean, var, 1.2, 3.0, 0.25)
    expected = -((mean - 1.2) ** 2 + var) / 6.0 + 0.5 * np.log(1.0 + var / 0.0625)
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-14)


def test_logistic_tau2_endpoints_and_midpoint():
    # p = 0: 0.6 + 19.4 / (1 + e^{-4}) = 19.6510675267
    assert logistic_tau2(0.0) == pytest.approx(0.6 + 19.4 / (1.0 + math.exp(-4.0)), abs=1e-12)
    assert logistic_tau2(0.0) == pytest.approx(19.651067526735424, abs=1e-12)
    # p = p0 = 0.4: exactly halfway, (20 + 0.6) / 2 = 10.3
    assert logistic_tau2(0.4) == pytest.approx(10.3, abs=1e-12)
    # p = 1: 0.6 + 19.4 / (1 + e^6) = 0.6479688892
    assert logistic_tau2(1.0) == pytest.approx(0.6479688892387145, abs=1e-12)
    p = np.linspace(0.0, 1.0, 11)
    assert np.all(np.diff(logistic_tau2(p)) < 0), "tau^2 must fall with progress"


def test_logistic_tau2_respects_its_parameters():
    # tau2_max 10, tau2_min 1, p0 0.5, k 4 at p = 0.25: 1 + 9 / (1 + e^{-1})
    value = logistic_tau2(0.25, tau2_max=10.0, tau2_min=1.0, p0=0.5, k=4.0)
    assert value == pytest.approx(1.0 + 9.0 / (1.0 + math.exp(-1.0)), abs=1e-12)


@pytest.mark.parametrize("progress", [0.0, 0.4, 0.7, 1.0])
def test_adaptive_efe_uses_the_schedule_at_the_states_progress(progress):
    aefe = AdaptiveEFE()
    tau2 = 0.6 + 19.4 / (1.0 + math.exp(10.0 * (progress - 0.4)))
    assert aefe.tau2(progress) == pytest.approx(tau2, abs=1e-12)
    state = ObjectiveState(best_value=0.8, progress=progress, sensor_noise_std=0.3)
    expected = -0.51 / (2.0 * tau2) + EPISTEMIC
    assert aefe(MU, VAR, state) == pytest.approx(expected, abs=1e-12)


def test_adaptive_efe_at_progress_0_7_by_hand():
    # tau2(0.7) = 0.6 + 19.4 / (1 + e^3) = 1.5200619396; aEFE = -0.51 / 3.0401238793 + 0.9401564333
    state = ObjectiveState(best_value=0.8, progress=0.7, sensor_noise_std=0.3)
    assert AdaptiveEFE()(MU, VAR, state) == pytest.approx(
        -0.51 / (2 * 1.5200619396447963) + 0.9401564332847501, abs=1e-12)


def test_expected_improvement_at_hand_computed_point():
    # s = 0.7071067812, z = 0.2 / s = 0.2828427125, Phi(z) = 0.6113512, phi(z) = 0.3833063
    # EI = 0.2 * 0.6113512 + 0.7071068 * 0.3833063 = 0.3933040
    assert ExpectedImprovement()(MU, VAR, STATE) == pytest.approx(0.3933039556972636, abs=1e-12)


def test_expected_improvement_matches_scipy_norm_closed_form_and_monte_carlo():
    rng = np.random.default_rng(1)
    mean = rng.normal(0.0, 1.0, size=6)
    var = rng.uniform(0.05, 2.0, size=6)
    state = ObjectiveState(best_value=0.3, progress=0.5)
    ei = ExpectedImprovement()(mean, var, state)
    std = np.sqrt(var)
    closed = (mean - 0.3) * scipy.stats.norm.cdf((mean - 0.3) / std) + std * scipy.stats.norm.pdf(
        (mean - 0.3) / std)
    np.testing.assert_allclose(ei, closed, rtol=1e-12, atol=1e-14)
    draws = mean + std * rng.normal(size=(400_000, 6))
    improvement = np.maximum(draws - 0.3, 0.0)
    mc, mc_se = improvement.mean(axis=0), improvement.std(axis=0) / math.sqrt(len(draws))
    assert np.all(np.abs(ei - mc) < 5 * mc_se)


def test_expected_improvement_without_uncertainty_is_the_plain_improvement():
    state = ObjectiveState(best_value=0.5, progress=0.0)
    ei = ExpectedImprovement()(np.array([1.0, 0.5, 0.2]), np.zeros(3), state)
    np.testing.assert_allclose(ei, [0.5, 0.0, 0.0], atol=1e-12)


def test_upper_confidence_bound_at_hand_computed_point():
    # 1 + sqrt(2.5) * sqrt(0.5) = 1 + sqrt(1.25) = 2.1180339887
    assert UpperConfidenceBound()(MU, VAR, STATE) == pytest.approx(2.118033988749895, abs=1e-12)
    assert UpperConfidenceBound(beta=4.0)(MU, VAR, STATE) == pytest.approx(1 + 2 * math.sqrt(0.5))


def test_mutual_information_at_hand_computed_point():
    assert MutualInformation()(MU, VAR, STATE) == pytest.approx(EPISTEMIC, abs=1e-12)
    # sigma_n = 0.5: 0.5 ln(1 + 0.5 / 0.25) = 0.5 ln 3
    state = ObjectiveState(best_value=0.0, progress=0.0, sensor_noise_std=0.5)
    assert MutualInformation()(MU, VAR, state) == pytest.approx(0.5 * math.log(3.0), abs=1e-12)


def test_posterior_variance_is_the_variance_broadcast_to_the_means_shape():
    mean = np.zeros((2, 3))
    var = np.array([0.1, 0.2, 0.3])
    out = PosteriorVariance()(mean, var, STATE)
    assert out.shape == (2, 3)
    np.testing.assert_array_equal(out, np.broadcast_to(var, (2, 3)))


def test_make_objective_builds_each_named_objective_with_the_papers_parameters():
    assert OBJECTIVES.names()[:6] == ["aefe", "efe", "ei", "ucb", "mi", "var"]
    classes = {"aefe": AdaptiveEFE, "efe": EFE, "ei": ExpectedImprovement, "ucb": UpperConfidenceBound,
               "mi": MutualInformation, "var": PosteriorVariance}
    for name, cls in classes.items():
        assert type(make_objective(name)) is cls and make_objective(name) == cls()
    assert make_objective("efe", {"tau2": 5}) == EFE(tau2=5.0, kappa=0.1)
    with pytest.raises(ValueError, match="unknown objective 'coverage'; allowed: aefe, efe"):
        make_objective("coverage")  # a planner, not an objective
    with pytest.raises(ValueError, match=r"objective efe: tau2 must be a finite number from 1e-06 to 1e\+06, got -1"):
        make_objective("efe", {"tau2": -1})
    with pytest.raises(ValueError, match="objective ei has no parameter 'beta'; its parameters: none"):
        make_objective("ei", {"beta": 1.0})
