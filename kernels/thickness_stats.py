"""``thickness_stats``: summary statistics of a thickness map (Ateshian et al. 1991, Table 6)."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.kernels._geometry import vertex_areas

PERCENTILES = (5, 25, 50, 75, 95)
#: Below this mean (one micrometre, under any scanner's resolution) a ratio to the mean, the CoV,
#: is undefined: NaN (null in the JSON), not a huge number.
SMALLEST_MEAN_FOR_COV = 1e-3
STAT_NAMES = ("mean", "sd", "min", "max", "cov", "area_weighted_mean",
              "p05", "p25", "median", "p75", "p95", "valid_fraction")


def vertex_scalar_field(mesh, field: str, kernel_name: str) -> np.ndarray:
    """The per-vertex field ``field`` of ``mesh`` as float64 values, or a KernelError saying why not."""
    if field not in mesh.vertex_fields:
        raise KernelError(f"mesh {mesh.label!r} has no vertex field {field!r}",
                          hint=f"its vertex fields: {', '.join(mesh.vertex_fields) or 'none'}")
    values = np.asarray(mesh.vertex_fields[field], dtype=np.float64)
    if values.ndim != 1:
        raise KernelError(f"vertex field {field!r} has shape {values.shape}; {kernel_name} needs one value per vertex")
    return values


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


def region_statistics(values, vertices, faces, face_region, *, weighting="area") -> dict:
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

    Returns
    -------
    dict
        Region label (as str) -> statistics dict.
    """
    face_region = np.asarray(face_region)
    per_region = {}
    for region in np.unique(face_region):
        region_faces = faces[face_region == region]
        weights = vertex_areas(vertices, region_faces)
        members = np.unique(region_faces)
        per_region[str(region)] = field_statistics(values[members], weights[members], weighting=weighting)
    return per_region


@kernel(
    "thickness_stats",
    pops=[Input("mesh", keep=True, requires_fields=("thickness",),
                description="mesh carrying a per-vertex thickness (left on the stack)")],
    pushes=[
        Output("thickness_mean", unit="mm", description="mean over the vertices with a value (unweighted)"),
        Output("thickness_sd", unit="mm", description="standard deviation (population, weighted as `weighting`)"),
        Output("thickness_min", unit="mm", description="smallest value"),
        Output("thickness_max", unit="mm", description="largest value"),
        Output("thickness_cov", unit="%", description="coefficient of variation, sd / weighted mean (Table 6)"),
        Output("thickness_area_weighted_mean", unit="mm", description="mean over the surface area"),
        Output("thickness_p05", unit="mm", description="5th percentile (weighted as `weighting`)"),
        Output("thickness_p25", unit="mm", description="25th percentile"),
        Output("thickness_median", unit="mm", description="50th percentile"),
        Output("thickness_p75", unit="mm", description="75th percentile"),
        Output("thickness_p95", unit="mm", description="95th percentile"),
        Output("thickness_valid_fraction", unit="%", description="share of the vertices with a value"),
    ],
    params=[
        Param("field", str, "thickness", description="per-vertex field to summarise (its values in mm)"),
        Param("weighting", str, "area", description="weights of sd, cov and percentiles: vertex area or 1 per vertex",
              choices=("area", "vertex")),
    ],
)
def thickness_stats(ctx, mesh, *, field, weighting):
    """Mean, SD, min, max, coefficient of variation and percentiles of a thickness map.

    The statistics of Ateshian et al. (1991, Table 6) of the measured surface:
    ``thickness_mean`` is the plain mean over the vertices (their "mean over the
    nodes"), ``thickness_area_weighted_mean`` weights each vertex by a third of the
    area of its faces, so densely and sparsely meshed parts count by their area.
    With ``weighting: area`` (default) the SD, the CoV (SD / area-weighted mean) and
    the 5/25/50/75/95th percentiles are area-weighted too: statistics of the surface,
    not of the mesh. ``weighting: vertex`` gives the node statistics (one weight per
    vertex; SD / plain mean). Vertices whose value is NaN (rays that missed) are
    excluded; the share that had a value is pushed as ``thickness_valid_fraction``.

    When the mesh carries a per-face field ``region`` (e.g. medial/lateral), the
    same statistics per region go into the step report (``regions``); likewise per pair
    of parts (``parts``) when it carries ``pair_parts``' face field ``pair`` (e.g. the two
    tibial plateaus).

    ``field`` picks another per-vertex field (e.g. one saved under a different
    name); the results keep the ``thickness_`` names: rename them with ``as:``.
    """
    values = vertex_scalar_field(mesh, field, "thickness_stats")
    stats = field_statistics(values, vertex_areas(mesh.vertices, mesh.faces), weighting=weighting)
    ctx.note(field=field, weighting=weighting, n_valid=stats["n_valid"], n_nan=stats["n_nan"])
    if stats["n_valid"] == 0:
        ctx.warn(f"field {field!r} of mesh {mesh.label!r} holds no valid value: every statistic is NaN")
    if "region" in mesh.face_fields:
        regions = region_statistics(values, mesh.vertices, mesh.faces, mesh.face_fields["region"],
                                    weighting=weighting)
        ctx.note(regions=regions)
    if "pair" in mesh.face_fields:
        ctx.note(parts=region_statistics(values, mesh.vertices, mesh.faces, mesh.face_fields["pair"] + 1,
                                         weighting=weighting))
    return tuple(stats[name] for name in STAT_NAMES)
