"""Accuracy and precision of a measurement system (Ateshian et al. 1991, equations (10) to (15)).

The estimators behind ``cartpipe precision``: accuracy against check points (eqs. 10, 11),
Type I and Type II precision indices (eqs. 12, 13), the node precision index, and the
thickness precision (eqs. 14, 15). Lengths are in the unit of the inputs (mm in cartpipe).
Method: docs/methods/precision.md

References
----------
Ateshian GA, Soslowsky LJ, Mow VC (1991). Quantitation of articular surface topography and
cartilage thickness in knee joints using stereophotogrammetry. J Biomech 24(8):761-776.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.rigid_fit import rigid_fit


def coverage_factor(dof, coverage=0.95):
    """Two-tailed Student t value that turns a standard deviation into a coverage interval.

    Parameters
    ----------
    dof : float or ndarray
        Degrees of freedom (> 0; ``np.inf`` gives the normal quantile; Welch-Satterthwaite
        values need not be integers).
    coverage : float
        Probability covered by ``+-t s`` (0.95 in Ateshian et al. 1991).

    Returns
    -------
    float or ndarray
        ``t(1 - (1 - coverage) / 2, dof)``.

    Examples
    --------
    >>> round(float(coverage_factor(27)), 4), round(float(coverage_factor(np.inf)), 4)
    (2.0518, 1.96)
    """
    # Imported here: the registry imports every kernels module on each run, and
    # scipy.stats alone takes longer to import than a small pipeline takes to run.
    import scipy.stats

    dof = np.asarray(dof, dtype=np.float64)
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must lie in (0, 1), not {coverage}")
    if np.any(~(dof > 0)):
        raise ValueError(f"degrees of freedom must be positive, not {dof}")
    factor = scipy.stats.t.ppf(0.5 + coverage / 2.0, dof)
    return float(factor) if factor.ndim == 0 else factor


def expanded_uncertainty(sd, dof, coverage=0.95, factor=None):
    """Uncertainty ``U = k s`` of eq. (11), with ``k`` the Student t value or a given factor.

    Parameters
    ----------
    sd : float or ndarray
        Standard deviation(s) or precision index(es).
    dof : float
        Their degrees of freedom.
    coverage : float
        Two-tailed coverage probability of ``k``.
    factor : float, optional
        Use this coverage factor instead of Student's t (the paper rounds t to 2).

    Returns
    -------
    uncertainty : float or ndarray
    factor : float
        The coverage factor used.

    Examples
    --------
    >>> expanded_uncertainty(np.array([33.0, 34.0, 45.0]), 162, factor=2.0)
    (array([66., 68., 90.]), 2.0)
    """
    k = coverage_factor(dof, coverage) if factor is None else float(factor)
    return k * np.asarray(sd, dtype=np.float64), k


@dataclass(frozen=True)
class CheckPointErrors:
    """Errors of measured check points against their calibrated coordinates (eq. 10).

    Attributes
    ----------
    errors : (n, 3) ndarray
        ``aligned measured - calibrated`` per point and direction.
    mean : (3,) ndarray
        Mean error per direction (zero up to rounding: the alignment removes it).
    sd : (3,) ndarray
        Sample standard deviation ``sigma_i`` per direction (``n - 1`` in the denominator).
    dof : int
        ``n - 1``.
    alignment_rms : float
        RMS 3-D distance of the aligned points to the calibrated ones.
    rotation : (3, 3) ndarray
    translation : (3,) ndarray
        The alignment, ``aligned = measured @ rotation.T + translation``.

    Examples
    --------
    >>> calibrated = np.array([[0., 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    >>> check_point_errors(calibrated + [1, 2, 3], calibrated).translation.round(9).tolist()
    [-1.0, -2.0, -3.0]
    """

    errors: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    dof: int
    alignment_rms: float
    rotation: np.ndarray
    translation: np.ndarray


def check_point_errors(measured, calibrated) -> CheckPointErrors:
    """Align measured check points onto their calibrated coordinates and return the errors.

    The measured points are moved by :func:`cartpipe.geometry.rigid_fit.rigid_fit` first.
    Method: docs/methods/precision.md#accuracy-against-check-points-eqs-10-11

    Parameters
    ----------
    measured : (n, 3) array_like
        Coordinates measured by the system under test, in its own frame.
    calibrated : (n, 3) array_like
        The same points, same order, from the reference ("calibrated") measurement.

    Returns
    -------
    CheckPointErrors

    Raises
    ------
    ValueError
        Fewer than 3 points, mismatched shapes or collinear points.

    Notes
    -----
    The rigid fit uses 6 of the ``3 n`` error components, so ``sigma_i^2`` is biased low
    by about ``(n - 2) / (n - 1)`` (3.6 % in variance for n = 28); the paper, and this
    function, keep ``n - 1`` degrees of freedom.

    Examples
    --------
    >>> calibrated = np.array([[0., 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [10, 10, 10]])
    >>> result = check_point_errors(calibrated + [5, -3, 2], calibrated)
    >>> bool(result.alignment_rms < 1e-12), result.dof
    (True, 4)
    """
    measured = np.asarray(measured, dtype=np.float64)
    calibrated = np.asarray(calibrated, dtype=np.float64)
    rotation, translation, rms = rigid_fit(measured, calibrated)
    errors = measured @ rotation.T + translation - calibrated
    return CheckPointErrors(errors, errors.mean(axis=0), errors.std(axis=0, ddof=1), len(errors) - 1, rms,
                            rotation, translation)


def pooled_sd(sds, dofs):
    """Pool the SDs of repeated sets: ``sqrt(sum nu_k s_k^2 / sum nu_k)`` with ``sum nu_k`` dof.

    For sets of equal size this is the root-mean-square of the set SDs, the "RMS" row of
    Ateshian et al. (1991), Tables 1 and 2.

    Parameters
    ----------
    sds : (N, c) array_like
        One row of per-direction SDs per set.
    dofs : (N,) array_like
        Degrees of freedom of each set.

    Returns
    -------
    sd : (c,) ndarray
    dof : float

    Examples
    --------
    >>> sd, dof = pooled_sd([[33, 34, 48], [29, 33, 48], [36, 36, 42]], [27, 27, 27])
    >>> sd.round(2).tolist(), dof
    ([32.79, 34.36, 46.09], 81.0)
    """
    sds = np.atleast_2d(np.asarray(sds, dtype=np.float64))
    dofs = np.asarray(dofs, dtype=np.float64).reshape(-1)
    if len(dofs) != len(sds) or np.any(~(dofs > 0)):
        raise ValueError("need one positive number of degrees of freedom per set")
    return np.sqrt(dofs @ sds ** 2 / dofs.sum()), float(dofs.sum())


def precision_index(pair_variances, n_sets):
    """Precision index of eq. (13) from the variances of all N(N-1)/2 pairwise differences.

    ``s_i^2 = sum_{k<l} s_{kl,i}^2 / (N (N - 1))``, the SD of one measurement.
    Method: docs/methods/precision.md#type-i-precision-eq-13

    Parameters
    ----------
    pair_variances : (P, c) array_like
        Sample variance of the differences of each pair of sets, per component, with
        ``P = N (N - 1) / 2``.
    n_sets : int
        N, the number of repeated measurements (at least 2).

    Returns
    -------
    (c,) ndarray

    Examples
    --------
    >>> precision_index([[2.0], [2.0], [2.0]], 3).tolist()
    [1.0]
    """
    pair_variances = np.atleast_2d(np.asarray(pair_variances, dtype=np.float64))
    if n_sets < 2 or len(pair_variances) != n_sets * (n_sets - 1) // 2:
        raise ValueError(f"{n_sets} sets have {n_sets * (n_sets - 1) // 2} pairs, not {len(pair_variances)}")
    return np.sqrt(pair_variances.sum(axis=0) / (n_sets * (n_sets - 1)))


def precision_dof(n_points, n_sets) -> float:
    """Degrees of freedom ``(n - 1)(N - 1)`` of a precision index (Ateshian et al. 1991, eq. 13).

    Parameters
    ----------
    n_points : int
        Points (or vertices) measured in every set.
    n_sets : int
        Repeated measurement sets.

    Returns
    -------
    float

    Examples
    --------
    >>> precision_dof(12, 3)
    22.0
    """
    return float((n_points - 1) * (n_sets - 1))


@dataclass(frozen=True)
class PairwisePrecision:
    """Result of :func:`pairwise_precision`.

    Attributes
    ----------
    index : (c,) ndarray
        Precision index per component.
    dof : float
        ``(n - 1)(N - 1)``.
    pairs : (P, 2) int ndarray
        The set pairs ``(k, l)``, ``k < l`` (0-based).
    pair_sd : (P, c) ndarray
        SD of the differences of each pair (``sqrt 2`` times the index when all agree).

    Examples
    --------
    >>> sets = np.array([[[0.0], [1.0]], [[0.1], [1.0]], [[0.0], [1.1]]])
    >>> pairwise_precision(sets).pairs.tolist()
    [[0, 1], [0, 2], [1, 2]]
    """

    index: np.ndarray
    dof: float
    pairs: np.ndarray
    pair_sd: np.ndarray


def pairwise_precision(measurements) -> PairwisePrecision:
    """Type I precision: the same n points measured N times, in one frame (eqs. 12, 13).

    For every pair of sets ``k < l`` the differences ``p^{jk} - p^{jl}`` of the n points
    give a sample variance per direction; :func:`precision_index` averages them.

    Parameters
    ----------
    measurements : (N, n, c) array_like
        N sets of the same n points (same order), c coordinates each.

    Returns
    -------
    PairwisePrecision

    Notes
    -----
    The pairwise estimate equals the residual mean square of a two-way analysis of
    variance (points x sets): the sample variance of the differences removes each pair's
    mean offset, so a set that is shifted as a whole does not count as imprecision.

    Examples
    --------
    >>> sets = np.array([[[0.0], [1.0], [2.0]], [[0.1], [1.0], [2.1]], [[0.0], [0.9], [2.0]]])
    >>> result = pairwise_precision(sets)
    >>> result.index.round(4).tolist(), result.dof
    ([0.0333], 4.0)
    """
    measurements = np.asarray(measurements, dtype=np.float64)
    if measurements.ndim != 3:
        raise ValueError(f"need an (N sets, n points, c) array, got shape {measurements.shape}")
    n_sets, n_points = measurements.shape[:2]
    if n_sets < 2 or n_points < 2:
        raise ValueError(f"need at least 2 sets of at least 2 points, got {n_sets} sets of {n_points}")
    pairs = np.column_stack(np.triu_indices(n_sets, 1))
    variances = np.array([np.var(measurements[i] - measurements[j], axis=0, ddof=1) for i, j in pairs])
    return PairwisePrecision(precision_index(variances, n_sets), precision_dof(n_points, n_sets), pairs,
                             np.sqrt(variances))


def welch_satterthwaite(sds, dofs):
    """Effective degrees of freedom of a root-sum-square of SDs (eq. 15).

    ``nu = (sum s_k^2)^2 / sum (s_k^4 / nu_k)``.

    Parameters
    ----------
    sds : (K, ...) array_like
        The K combined SDs (along the first axis; further axes are components).
    dofs : (K,) or (K, ...) array_like
        Their degrees of freedom.

    Returns
    -------
    float or ndarray
        ``inf`` where every SD is zero (the combination is exactly zero).

    Examples
    --------
    >>> round(float(welch_satterthwaite([58.0, 34.0], [1910, 1930])))
    3087
    """
    sds = np.asarray(sds, dtype=np.float64)
    dofs = np.asarray(dofs, dtype=np.float64)
    if dofs.ndim == 1:
        dofs = dofs.reshape((len(sds),) + (1,) * (sds.ndim - 1))
    dofs = np.broadcast_to(dofs, sds.shape)
    if np.any(~(dofs > 0)):
        raise ValueError("degrees of freedom must be positive")
    variances = sds ** 2
    denominator = np.sum(variances ** 2 / dofs, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dof = np.where(denominator > 0, np.sum(variances, axis=0) ** 2 / denominator, np.inf)
    return float(dof) if dof.ndim == 0 else dof


@dataclass(frozen=True)
class ThicknessPrecision:
    """Result of :func:`thickness_precision` (per component).

    Attributes
    ----------
    index : (c,) ndarray
        Precision of the thickness, ``sqrt(s_b^2 + s_c^2)``.
    dof : (c,) ndarray
        Its Welch-Satterthwaite degrees of freedom.

    Examples
    --------
    >>> thickness_precision([3.0], 100, [4.0], 100).index.tolist()
    [5.0]
    """

    index: np.ndarray
    dof: np.ndarray


def thickness_precision(bone_index, bone_dof, cartilage_index, cartilage_dof) -> ThicknessPrecision:
    """Precision of a thickness from the bone and cartilage precision indices (eqs. 14, 15).

    A thickness is a difference of a cartilage and a bone surface point, so its index is
    the root-sum-square ``s_t = sqrt(s_b^2 + s_c^2)`` per component, with the
    Welch-Satterthwaite degrees of freedom.

    Parameters
    ----------
    bone_index, cartilage_index : (c,) array_like
        Precision indices per component (Type II, Ateshian et al. 1991, Table 4).
    bone_dof, cartilage_dof : float or (c,) array_like

    Returns
    -------
    ThicknessPrecision

    Examples
    --------
    Ateshian et al. (1991), Tables 4 and 5 (micrometres):

    >>> result = thickness_precision([11, 6, 34], 1930, [27, 23, 58], 1910)
    >>> result.index.round().tolist(), result.dof.round().tolist()
    ([29.0, 24.0, 67.0], [2528.0, 2169.0, 3087.0])
    """
    bone_index = np.atleast_1d(np.asarray(bone_index, dtype=np.float64))
    cartilage_index = np.atleast_1d(np.asarray(cartilage_index, dtype=np.float64))
    if bone_index.shape != cartilage_index.shape:
        raise ValueError(f"{bone_index.size} bone and {cartilage_index.size} cartilage components")
    sds = np.stack([bone_index, cartilage_index])
    dofs = np.stack([np.broadcast_to(np.asarray(bone_dof, dtype=np.float64), bone_index.shape),
                     np.broadcast_to(np.asarray(cartilage_dof, dtype=np.float64), bone_index.shape)])
    dof = np.atleast_1d(welch_satterthwaite(sds, dofs))
    return ThicknessPrecision(np.sqrt(np.sum(sds ** 2, axis=0)), dof)


@dataclass(frozen=True)
class NodePrecision:
    """Result of :func:`node_precision`.

    Attributes
    ----------
    index : float
        SD of one scan vertex along the surface normal (the scanner's point noise).
    intercept, slope : float
        Fit ``E[r^2] = intercept + slope * g`` of the squared deviations ``r`` against the
        corner weight square ``g`` of the tip (units: length squared).
    mean_corner_weight_square : float
        Mean ``g`` over the deviations (1/2 for tips uniformly spread over triangles).

    Examples
    --------
    Scans that share their vertices (``g = 1`` everywhere): a deviation is the difference of
    two vertex errors, so its variance is twice the vertex variance:

    >>> result = node_precision([np.array([0.1, -0.1, 0.1, -0.1])], [np.ones(4)])
    >>> round(result.index, 6), round(result.mean_corner_weight_square, 6)
    (0.08165, 1.0)
    """

    index: float
    intercept: float
    slope: float
    mean_corner_weight_square: float


def node_precision(deviations, corner_weight_squares) -> NodePrecision:
    """Per-vertex noise of a scanner from the deviations between pairs of its scans.

    Parameters
    ----------
    deviations : sequence of (n_kl,) array_like
        Signed deviations of every compared pair of scans (valid vertices only).
    corner_weight_squares : sequence of (n_kl,) array_like
        The :attr:`SurfaceDeviation.corner_weight_square` of the same vertices.

    Returns
    -------
    NodePrecision

    Notes
    -----
    The squared deviations, centred per pair, are fitted against g and read at ``g = 1``:
    ``s = sqrt((intercept + slope) / 2)``; a fit outside the model (``0 <= slope <= intercept``)
    is fitted again on its border.
    Method: docs/methods/precision.md#type-ii-precision-the-papers-index-and-the-node-index

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> g = rng.uniform(1 / 3, 1, 200000)
    >>> d = rng.normal(0, 0.05, g.size) - rng.normal(0, 0.05 * np.sqrt(g))
    >>> round(node_precision([d], [g]).index, 3)
    0.05
    """
    squared, weights = [], []
    for deviation, weight in zip(deviations, corner_weight_squares, strict=True):
        deviation = np.asarray(deviation, dtype=np.float64)
        if len(deviation) < 3:
            raise ValueError("every pair needs at least 3 deviations")
        residual = deviation - deviation.mean()
        squared.append(residual ** 2 * (len(deviation) / (len(deviation) - 1)))
        weights.append(np.asarray(weight, dtype=np.float64))
    if not squared:
        raise ValueError("no pairs of scans to compare")
    squared, weights = np.concatenate(squared), np.concatenate(weights)
    # When every g is 1 (the scans share their vertices) lstsq returns the minimum-norm
    # fit, whose value at g = 1 is still the mean squared deviation.
    (intercept, slope), *_ = np.linalg.lstsq(np.column_stack([np.ones_like(weights), weights]), squared,
                                             rcond=None)
    # The model holds intercept = s^2 (1 + rho) >= slope = s^2 (1 - rho) >= 0 (rho in [0, 1]). A fit
    # outside it is the noise of a narrow range of g, or tips drawn towards the vertices by the
    # deviation itself (scans sharing one triangulation: g 0.94-1, slope -0.35 mm^2, which read
    # at g = 1 gave half the true noise): fitted again on the border of the model.
    if slope < 0:  # rho = 1: a constant
        intercept, slope = float(squared.mean()), 0.0
    elif slope > intercept:  # rho = 0: intercept = slope
        intercept = slope = float(squared.sum() / (1.0 + weights).sum())
    return NodePrecision(float(np.sqrt(max(intercept + slope, 0.0) / 2.0)), float(intercept), float(slope),
                         float(weights.mean()))


