"""Estimators of Ateshian et al. (1991), eqs. (10) to (15), against the paper's tables and known noise."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cartpipe.apps.precision_synth import random_rigid_motion
from cartpipe.stats.precision_stats import check_point_errors, coverage_factor, expanded_uncertainty, node_precision, pairwise_precision, pooled_sd, precision_dof, precision_index, thickness_precision, welch_satterthwaite


# Ateshian et al. 1991, Tables 1 and 2: sigma_1 and sigma_3 of the six sets (micrometres;
# the sigma_2 column did not survive the scan of the paper) and their RMS rows.
TABLE1_SIGMA1, TABLE1_SIGMA3 = [33, 29, 36, 33, 34, 33], [48, 48, 42, 48, 41, 45]


TABLE2_SIGMA1, TABLE2_SIGMA3 = [32, 30, 26, 31, 24, 28], [31, 48, 36, 39, 31, 39]


def _two_way_residual_sd(measurements):
    """Residual mean square of a points x sets analysis of variance, per component."""
    residual = (measurements - measurements.mean(axis=0, keepdims=True) - measurements.mean(axis=1, keepdims=True)
                + measurements.mean(axis=(0, 1), keepdims=True))
    n_sets, n_points = measurements.shape[:2]
    return np.sqrt(np.sum(residual ** 2, axis=(0, 1)) / ((n_sets - 1) * (n_points - 1)))


def test_coverage_factor_is_the_two_tailed_student_t():
    assert coverage_factor(27) == pytest.approx(2.0518, abs=1e-4)
    assert coverage_factor(135) == pytest.approx(1.9776, abs=1e-4)
    assert coverage_factor(np.inf) == pytest.approx(1.95996, abs=1e-5)
    assert coverage_factor(10, coverage=0.99) == pytest.approx(3.1693, abs=1e-4)
    assert np.allclose(coverage_factor(np.array([27.0, 1e9])), [coverage_factor(27), coverage_factor(np.inf)])
    for bad in ({"dof": 0}, {"dof": np.nan}, {"dof": 5, "coverage": 1.0}):
        with pytest.raises(ValueError):
            coverage_factor(**bad)


def test_table3_is_twice_the_rms_sigmas():
    # The paper substitutes the RMS rows into eq. (11) with t rounded to 2.
    vertical, k = expanded_uncertainty([33, 34, 45], 162, factor=2)
    horizontal, _ = expanded_uncertainty([29, 26, 38], 162, factor=2)
    assert k == 2 and vertical.tolist() == [66, 68, 90] and horizontal.tolist() == [58, 52, 76]
    exact, t = expanded_uncertainty([33.0], 162)
    assert t == pytest.approx(1.9747, abs=1e-4) and exact[0] == pytest.approx(65.17, abs=0.01)


def test_pooled_sd_reproduces_the_rms_rows_of_tables_1_and_2():
    sets = np.column_stack([TABLE1_SIGMA1, TABLE1_SIGMA3])
    sd, dof = pooled_sd(sets, [27] * 6)
    assert np.round(sd).tolist() == [33, 45] and dof == 6 * 27
    sd, _ = pooled_sd(np.column_stack([TABLE2_SIGMA1, TABLE2_SIGMA3]), [27] * 6)
    assert np.round(sd).tolist() == [29, 38]


def test_pooled_sd_weights_sets_by_their_degrees_of_freedom():
    sd, dof = pooled_sd([[1.0], [2.0]], [1, 3])
    assert sd[0] == pytest.approx(np.sqrt((1 + 3 * 4) / 4)) and dof == 4
    with pytest.raises(ValueError):
        pooled_sd([[1.0], [2.0]], [1])


def test_check_point_errors_remove_the_misplacement_and_keep_the_noise():
    rng = np.random.default_rng(3)
    calibrated = rng.uniform(-30, 30, (28, 3))
    noise = rng.normal(0, 0.03, calibrated.shape)
    results = []
    for seed in range(3):
        rotation, translation = random_rigid_motion(np.random.default_rng(seed), 20.0, 50.0, np.zeros(3))
        results.append(check_point_errors((calibrated + noise) @ rotation.T + translation, calibrated))
    for result in results:
        assert result.dof == 27
        assert np.abs(result.mean).max() < 1e-12
        assert np.allclose(result.sd, results[0].sd, atol=1e-12)
        assert np.allclose(result.sd, np.std(result.errors, axis=0, ddof=1))
    with pytest.raises(ValueError):
        check_point_errors(calibrated[:2], calibrated[:2])


def test_check_point_variance_is_biased_low_by_the_six_fitted_parameters():
    # Documented in check_point_errors: E[sigma_i^2] = s^2 (n - 2) / (n - 1) for n points.
    rng = np.random.default_rng(8)
    calibrated = rng.uniform(-30, 30, (28, 3))
    ratios = [check_point_errors(calibrated + rng.normal(0, 0.03, calibrated.shape), calibrated).sd ** 2 / 0.03 ** 2
              for _ in range(1000)]
    assert np.mean(ratios) == pytest.approx(26 / 27, rel=0.02)


@settings(max_examples=40, deadline=None)
@given(n_sets=st.integers(2, 7), n_points=st.integers(3, 30), seed=st.integers(0, 2 ** 31))
def test_pairwise_precision_is_the_two_way_residual_sd(n_sets, n_points, seed):
    rng = np.random.default_rng(seed)
    measurements = rng.normal(size=(n_sets, n_points, 3)) * rng.uniform(0.1, 2.0, 3)
    measurements += rng.normal(size=(n_sets, 1, 3)) * 5.0  # whole-set offsets are not imprecision
    result = pairwise_precision(measurements)
    assert np.allclose(result.index, _two_way_residual_sd(measurements), rtol=1e-10)
    assert result.dof == (n_points - 1) * (n_sets - 1)
    assert result.pairs.shape == (n_sets * (n_sets - 1) // 2, 2)


def test_pairwise_precision_recovers_the_noise_of_one_measurement():
    rng = np.random.default_rng(11)
    truth = rng.uniform(-20, 20, (2000, 3))
    sigma = np.array([0.01, 0.02, 0.04])
    result = pairwise_precision(truth + rng.normal(size=(6, 2000, 3)) * sigma)
    assert np.allclose(result.index, sigma, rtol=0.03)
    # Each pair's differences carry both measurements' noise.
    assert np.allclose(result.pair_sd, np.sqrt(2) * sigma, rtol=0.08)


def test_precision_index_needs_every_pair():
    assert precision_index([[8.0, 2.0]], 2).tolist() == [2.0, 1.0]
    with pytest.raises(ValueError):
        precision_index([[1.0], [1.0]], 3)
    assert precision_dof(387, 6) == 1930


def test_welch_satterthwaite_limits():
    assert welch_satterthwaite([1.0, 1.0], [10, 10]) == pytest.approx(20.0)
    assert welch_satterthwaite([3.0, 0.0], [10, 99]) == pytest.approx(10.0)
    assert welch_satterthwaite([0.0, 0.0], [10, 10]) == np.inf
    per_component = welch_satterthwaite(np.array([[1.0, 3.0], [1.0, 0.0]]), [10, 20])
    assert np.allclose(per_component, [4 / 0.15, 10.0])


def test_thickness_precision_reproduces_table_5():
    # Table 4 Type II indices (micrometres) of the patella bone and cartilage; their
    # degrees of freedom are the nu_b and nu_c of Table 5.
    result = thickness_precision([11, 6, 34], 1930, [27, 23, 58], 1910)
    assert np.round(result.index).tolist() == [29, 24, 67]
    assert np.round(result.dof[:2]).tolist() == [2528, 2169]
    assert result.dof[2] == pytest.approx(3081, rel=0.003)  # Table 5 computed it from unrounded indices
    assert 2 * result.index[2] == pytest.approx(134, abs=1)  # "134 um (95 % coverage)"
    with pytest.raises(ValueError):
        thickness_precision([1.0, 2.0], 10, [1.0], 10)


@pytest.mark.parametrize("rho", [0.0, 0.5, 1.0])
def test_node_precision_recovers_vertex_noise_for_any_corner_correlation(rho):
    # d = e_k - sum w e_l with corners correlated by rho: Var = s^2 (1 + rho) + s^2 (1 - rho) g.
    rng = np.random.default_rng(int(rho * 10))
    sigma = 0.05
    deviations, weights = [], []
    for _ in range(6):
        w = rng.dirichlet(np.ones(3), 20000)
        g = np.sum(w ** 2, axis=1)
        shared = rng.normal(0, sigma, (len(w), 1))
        corners = np.sqrt(rho) * shared + np.sqrt(1 - rho) * rng.normal(0, sigma, (len(w), 3))
        deviations.append(rng.normal(0, sigma, len(w)) - np.sum(w * corners, axis=1) + rng.normal())
        weights.append(g)
    node = node_precision(deviations, weights)
    assert node.index == pytest.approx(sigma, rel=0.03)
    assert node.mean_corner_weight_square == pytest.approx(0.5, abs=0.01)
    paper = precision_index([[np.var(d, ddof=1)] for d in deviations[:1]], 2)[0]
    assert paper == pytest.approx(sigma * np.sqrt((1 + rho + (1 - rho) * 0.5) / 2), rel=0.03)


def test_node_precision_of_scans_sharing_their_vertices_is_half_the_mean_square():
    rng = np.random.default_rng(5)
    deviation = rng.normal(0, 0.1, 5000)
    node = node_precision([deviation], [np.ones(5000)])
    assert node.index == pytest.approx(np.sqrt(np.var(deviation, ddof=1) / 2), rel=1e-9)
    with pytest.raises(ValueError):
        node_precision([], [])
