"""Summary statistics of a per-vertex field, e.g. a thickness map (Ateshian et al. 1991, Table 6):
mean, SD, extremes, CoV, area-weighted mean and weighted percentiles, whole or per region."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.vertex_geometry import vertex_areas

PERCENTILES = (5, 25, 50, 75, 95)


#: Below this mean (one micrometre, under any scanner's resolution) a ratio to the mean, the CoV,
#: is undefined: NaN (null in the JSON), not a huge number.
SMALLEST_MEAN_FOR_COV = 1e-3


STAT_NAMES = ("mean", "sd", "min", "max", "cov", "area_weighted_mean",
              "p05", "p25", "median", "p75", "p95", "valid_fraction")


def weighted_percentiles(values, weights, percentiles):
    """Percentiles of a weighted sample (each value stands for its weight's share of the total).

    A value's weight is centred on it in the cumulative distribution (the midpoint rule),
    so equal weights give ``np.percentile(..., method="hazen")``.

    Parameters
    ----------
    values : (n,) float ndarray
    weights : (n,) float ndarray
        Non-negative, positive sum.
    percentiles : sequence of float
        In [0, 100].

    Returns
    -------
    (k,) float ndarray

    Examples
    --------
    >>> weighted_percentiles(np.array([1.0, 2.0, 3.0]), np.ones(3), [50]).tolist()
    [2.0]
    >>> weighted_percentiles(np.array([1.0, 2.0]), np.array([1.0, 3.0]), [50]).tolist()
    [1.75]
    """
    order = np.argsort(values, kind="stable")
    v, w = values[order], weights[order]
    total = w.sum()
    centre = (np.cumsum(w) - 0.5 * w) / total * 100.0
    return np.interp(np.asarray(percentiles, dtype=np.float64), centre, v)


def field_statistics(values: np.ndarray, weights: np.ndarray, *, weighting: str = "area") -> dict:
    """Table-6 statistics of a per-vertex field, NaNs excluded.

    Parameters
    ----------
    values : (n,) float ndarray
        NaN marks vertices without a value (rays that missed).
    weights : (n,) float ndarray
        Vertex areas.
    weighting : {"area", "vertex"}
        Weights of ``sd``, ``cov`` and the percentiles: the vertex areas (statistics of
        the surface, independent of how densely each part is meshed) or 1 per vertex
        (statistics of the nodes, as in Ateshian et al. 1991 on their uniform grid).

    Returns
    -------
    dict
        ``mean`` (over vertices, unweighted), ``area_weighted_mean``, ``sd``
        (population, weighted as asked), ``min``, ``max``, ``cov`` (sd / weighted
        mean, in %; NaN when that mean is not above :data:`SMALLEST_MEAN_FOR_COV`),
        ``p05`` ... ``p95`` and ``median``, ``valid_fraction`` (in %),
        plus ``n_valid`` and ``n_nan``. All NaN when no value is valid.

    Examples
    --------
    >>> s = field_statistics(np.array([1.0, 3.0, np.nan]), np.array([1.0, 3.0, 1.0]))
    >>> s["mean"], s["area_weighted_mean"], s["n_nan"]
    (2.0, 2.5, 1)
    """
    values = np.asarray(values, dtype=np.float64)
    valid = np.isfinite(values)
    n_valid = int(valid.sum())
    stats = dict.fromkeys(STAT_NAMES, float("nan"))
    stats.update(n_valid=n_valid, n_nan=len(values) - n_valid)
    if len(values):
        stats["valid_fraction"] = 100.0 * n_valid / len(values)
    if n_valid == 0:
        return stats
    v, area = values[valid], np.asarray(weights, dtype=np.float64)[valid]
    if not area.sum() > 0:
        area = np.ones_like(v)  # only degenerate faces around the valid vertices
    w = area if weighting == "area" else np.ones_like(v)
    weighted_mean = float(np.average(v, weights=w))
    sd = float(np.sqrt(np.average((v - weighted_mean) ** 2, weights=w)))
    stats.update(mean=float(v.mean()), area_weighted_mean=float(np.average(v, weights=area)), sd=sd,
                 min=float(v.min()), max=float(v.max()),
                 cov=100.0 * sd / weighted_mean if weighted_mean > SMALLEST_MEAN_FOR_COV else float("nan"))
    for name, value in zip(("p05", "p25", "median", "p75", "p95"), weighted_percentiles(v, w, PERCENTILES)):
        stats[name] = float(value)
    return stats


def region_statistics(values, vertices, faces, face_region, *, weighting="area", face_areas=None) -> dict:
    """:func:`field_statistics` per face region.

    A region's vertices are those of its faces, weighted by a third of the area of
    the region's faces around them (a vertex on a region border counts in both).

    Parameters
    ----------
    values : (n,) float ndarray
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    face_region : (m,) ndarray
        Region label of each face (ints or strings).
    weighting : {"area", "vertex"}
    face_areas : (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_areas` of ``faces``, when the caller has them
        (``mesh.face_areas``).

    Returns
    -------
    dict
        Region label (as str) -> statistics dict.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> f = np.array([[0, 1, 2], [1, 3, 2]])
    >>> stats = region_statistics(np.array([1.0, 2.0, 3.0, 4.0]), v, f, ["lateral", "medial"])
    >>> sorted(stats), stats["medial"]["mean"]
    (['lateral', 'medial'], 3.0)
    """
    face_region = np.asarray(face_region)
    faces = np.asarray(faces)
    per_region = {}
    for region in np.unique(face_region):
        in_region = face_region == region
        region_faces = faces[in_region]
        weights = vertex_areas(vertices, region_faces, None if face_areas is None else face_areas[in_region])
        # The region's vertices in increasing order, as np.unique would give them, without a sort.
        members = np.flatnonzero(np.bincount(region_faces.ravel(), minlength=len(vertices)))
        per_region[str(region)] = field_statistics(values[members], weights[members], weighting=weighting)
    return per_region


