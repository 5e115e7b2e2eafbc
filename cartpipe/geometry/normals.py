"""Vertex and face normals at a declared length scale, so that vertex noise does not tilt them.

The normal of a scanned surface at one vertex, taken from its one ring of faces, follows
the scanner noise: at 0.02 mm noise and 0.3 mm spacing it tilts by a median 4 degrees and
up to ~50 degrees. Thickness rays, the trimming wall criterion and the contact facing
rule need the normal of the surface at the scale of the anatomy instead.

Method
------
Start from the area-weighted vertex normals (the sum of the adjacent faces' cross
products) and diffuse that vector field over the mesh's edge graph: each pass replaces
a vertex's vector by the mean over itself and its edge neighbours. After ``k`` passes
the weights form a discrete Gaussian over the surface whose variance per tangent axis
is ``k`` times one pass's variance ``s^2`` (measured on the mesh, about 0.43 times the
squared edge length on a regular mesh). ``k`` is chosen so that two standard
deviations reach ``radius``: about 95 % of the weight comes from the surface within
``radius`` of the vertex, measured along the surface. Diffusing on the graph, rather than
collecting faces in a Euclidean ball, never mixes the two sides of a thin plate or two
separate parts. Each pass is one sparse product, so 1 mm on a 0.3 mm mesh (~11 passes)
costs a few tens of milliseconds at 150k vertices.

Limits
------
``k`` comes from one pass's variance averaged over all vertices, but a pass moves as far
as the local edges are long. Where a mesh mixes regular triangles with stretched ones
(the 2.5 mm rim flap of ``cartpipe synth layer --tissue 2.5``: 1 % of its edges are 7 to
21 times the median length), the mean is inflated and the regular part is averaged over
less than ``radius``: about 0.6 mm at 1 mm on that specimen's cartilage (measured by
diffusing the coordinates), while its bone and every even mesh get the full radius.
Excluding the stretched part from the mean gives the declared radius there, but then
trimming criterion (c), whose defaults were set on these normals, no longer finds the
flap's wall (noisy 2 x 300k volume 1492.8 -> 1601.2 mm^3): the two are to be changed
together. Cost grows as ``k`` times the vertex count, i.e. as the square of the vertex
count at a fixed radius: 0.36 s for both surfaces at 2 x 300k faces (0.09 mm spacing),
5.7 s at 2 x 1.2M, while at the scanners' 0.3 mm spacing and on every mesh of
``../shared/real-data`` ``k`` is 0 to 6.

References
----------
Ateshian G. A. et al. (1991), J. Biomech. 24(8): thickness along the bone normal.
Grabner G. et al. (2007): scans with 0.03 mm noise at ~0.3 mm spacing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: scipy is imported where it is used
    import scipy.sparse as sp

from cartpipe.geometry.vertex_geometry import area_weighted_normal_sums

# Enough passes for radius / spacing up to ~30; beyond that the radius is effectively capped.
MAX_PASSES = 400


def vertex_normals_at_scale(vertices, faces, radius_mm: float, *, return_passes: bool = False,
                            operator: AveragingOperator | None = None, face_normals=None):
    """Unit vertex normals of the surface within about ``radius_mm`` of each vertex.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Consistently wound; the normals follow the winding.
    radius_mm : float
        Scale of the estimate (two standard deviations of the Gaussian weights). 0 gives
        the raw area-weighted normals of each vertex's one ring.
    return_passes : bool
        Also return how many diffusion passes were made.
    operator : AveragingOperator, optional
        :func:`averaging_operator` of the mesh, when the caller keeps one (a mesh fact).
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of the faces, when the caller has them.

    Returns
    -------
    normals : (n, 3) float ndarray
        Unit vectors; zero rows for vertices that no non-degenerate face uses.
    passes : int
        Only with ``return_passes``.

    Examples
    --------
    A noisy plane: raw normals tilt, normals at 1 mm barely do.

    >>> rng = np.random.default_rng(0)
    >>> x, y = np.meshgrid(np.arange(0, 10, 0.3), np.arange(0, 10, 0.3))
    >>> v = np.column_stack([x.ravel(), y.ravel(), rng.normal(0, 0.02, x.size)])
    >>> n = x.shape[1]; i = np.arange(x.size).reshape(x.shape)
    >>> a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    >>> f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    >>> raw, smooth = vertex_normals_at_scale(v, f, 0.0), vertex_normals_at_scale(v, f, 1.0)
    >>> bool(np.degrees(np.arccos(raw[:, 2])).mean() > 3 * np.degrees(np.arccos(smooth[:, 2])).mean())
    True
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    field = area_weighted_normal_sums(vertices, faces, face_normals)
    passes = 0
    if radius_mm > 0 and len(faces):
        operator = operator or averaging_operator(vertices, faces)
        if operator.step_variance > 0:
            passes = passes_for_radius(radius_mm, operator.step_variance)
        # A vertex's raw sum scales with its ring's area; diffusing unit vectors weighs every
        # vertex alike, which is the right prior for a surface sampled evenly by a scanner.
        field = _unit(field)
        for _ in range(passes):
            field = operator.step @ field
    normals = _unit(field)
    return (normals, passes) if return_passes else normals


def passes_for_radius(radius_mm: float, step_variance: float) -> int:
    """Diffusion passes whose spread (two standard deviations) is closest to ``radius_mm``.

    Rounded to the nearest count, not up: on a mesh coarser than the radius a single pass
    would already average over more than the radius, so the estimate stays the raw one (0).

    Examples
    --------
    >>> passes_for_radius(1.0, 0.043), passes_for_radius(1.0, 0.97)
    (6, 0)
    """
    return int(min(MAX_PASSES, np.floor((0.5 * radius_mm) ** 2 / step_variance + 0.5)))


def face_normals_at_scale(vertices, faces, radius_mm: float, vertex_normals=None,
                          operator: AveragingOperator | None = None):
    """Unit face normals at a length scale: the mean of the face's three vertex normals at that scale.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    radius_mm : float
        As in :func:`vertex_normals_at_scale`.
    vertex_normals : (n, 3) float ndarray, optional
        :func:`vertex_normals_at_scale` of the mesh at ``radius_mm``, when the caller has them.
    operator : AveragingOperator, optional
        :func:`averaging_operator` of the mesh, when the caller keeps one (e.g. built from the
        mesh's cached edge table, ``averaging_operator(v, f, mesh.edge_table[1])``): without it
        the edge table is sorted again. Unused when ``vertex_normals`` is given.

    Returns
    -------
    (m, 3) float ndarray
        Unit vectors (zero where the three vertex normals cancel).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> face_normals_at_scale(v, np.array([[0, 1, 2]]), 1.0).tolist()
    [[0.0, 0.0, 1.0]]
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if vertex_normals is None:
        vertex_normals = vertex_normals_at_scale(vertices, faces, radius_mm, operator=operator)
    # Corner by corner into one array (the same sums as ``vertex_normals[faces].sum(axis=1)``,
    # without its (m, 3, 3) gather: ~86 MB at 1.2M faces).
    summed = vertex_normals[faces[:, 0]]
    summed += vertex_normals[faces[:, 1]]
    summed += vertex_normals[faces[:, 2]]
    return _unit(summed)


def tilt_deg(normals, reference) -> np.ndarray:
    """Angle in degrees between two arrays of unit vectors, row by row (NaN where either is zero).

    Examples
    --------
    >>> tilt_deg(np.array([[0., 0, 1]]), np.array([[0., 1, 0]])).tolist()
    [90.0]
    """
    normals, reference = np.asarray(normals, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    usable = (np.linalg.norm(normals, axis=1) > 0) & (np.linalg.norm(reference, axis=1) > 0)
    cosine = np.clip(np.einsum("ij,ij->i", normals, reference), -1.0, 1.0)
    return np.where(usable, np.degrees(np.arccos(cosine)), np.nan)


def tilt_summary(normals, reference, rows=None) -> dict:
    """Median, 95th percentile and maximum of :func:`tilt_deg` (degrees, 2 decimals) over ``rows``, for reports.

    Returns an empty dict when no row has both vectors.

    Examples
    --------
    >>> tilt_summary(np.array([[0., 0, 1], [0, 1, 0]]), np.array([[0., 0, 1], [0, 0, 1]]))
    {'median': 45.0, 'p95': 85.5, 'max': 90.0}
    """
    if rows is not None:
        normals, reference = np.asarray(normals)[rows], np.asarray(reference)[rows]
    tilt = tilt_deg(normals, reference)
    tilt = tilt[np.isfinite(tilt)]
    if not len(tilt):
        return {}
    median, p95 = np.percentile(tilt, [50, 95])
    return {"median": round(float(median), 2), "p95": round(float(p95), 2), "max": round(float(tilt.max()), 2)}


def _area_weighted_sums(vertices, faces):
    """Sum of the adjacent faces' cross products at every vertex (the raw area-weighted normal, unnormalised)."""
    return area_weighted_normal_sums(vertices, faces)


@dataclass(frozen=True)
class AveragingOperator:
    """One diffusion pass over a mesh's edge graph, and the spread it has.

    Attributes
    ----------
    step : (n, n) scipy.sparse.csr_matrix
        Row-stochastic, float64: row ``i`` averages vertex ``i`` with its edge neighbours
        (weight ``1 / (degree + 1)`` each). Within a row the columns run from the highest
        vertex index to the lowest: the order fixes the float rounding of every pass.
    step_variance : float
        One pass's mean squared displacement per tangent axis (half the mean over the used
        vertices of the weighted squared edge lengths), which sets how many passes make a
        given radius (:func:`passes_for_radius`).
    """

    step: sp.csr_matrix
    step_variance: float

    @cached_property
    def step_float32(self) -> sp.csr_matrix:
        """:attr:`step` in float32, for passes whose memory traffic matters more than their last digits."""
        return self.step.astype(np.float32)


def averaging_operator(vertices, faces, edges=None) -> AveragingOperator:
    """The averaging pass of the diffusion (:data:`AveragingOperator.step`) and its variance.

    Built straight in compressed-row form from the mesh's undirected edges: no sort of the
    ``6 m`` directed pairs (the mesh's edge table is sorted already; a caller holding a
    :class:`cartpipe.Mesh` passes ``mesh.edge_table[1]``).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    edges : (E, 2) int ndarray, optional
        Undirected edges of ``faces``, smaller vertex first, sorted
        (:func:`cartpipe.geometry.topology.edge_table`); computed when not given.

    Returns
    -------
    AveragingOperator

    Examples
    --------
    One triangle: every vertex averages itself and its two neighbours.

    >>> op = averaging_operator(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    >>> op.step.toarray().round(3).tolist()[0], round(op.step_variance, 4)
    ([0.333, 0.333, 0.333], 0.4444)
    """
    import scipy.sparse as sp

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = len(vertices)
    if edges is None:
        from cartpipe.geometry.topology import edge_table

        edges = edge_table(faces, n)[1]
    edges = np.asarray(edges).reshape(-1, 2)
    # Every index array in the smallest exact type: at 2 x 1.2M faces the int64 versions of the
    # temporaries below held ~250 MB at the peak of the trimming step.
    index = np.int32 if n < 2 ** 31 and 2 * len(edges) + n < 2 ** 31 else np.int64
    loop = edges[:, 0] == edges[:, 1]  # a degenerate face's repeated corner: counted on the diagonal
    upper = edges[~loop] if loop.any() else edges  # (low, high) pairs, sorted by low then high
    low, high = upper[:, 0].astype(index), upper[:, 1].astype(index)
    del upper
    up_count = np.bincount(low, minlength=n)
    low_count = np.bincount(high, minlength=n)
    diagonal = 1.0 + np.bincount(edges[loop, 0], minlength=n)
    row_length = up_count + low_count + 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(row_length, out=indptr[1:])
    inverse_degree = 1.0 / ((up_count + low_count) + diagonal)
    indices = np.empty(indptr[-1], dtype=index)
    # Every entry of row i weighs 1 / degree(i), the diagonal that times its loop count.
    data = np.repeat(inverse_degree, row_length)
    # Row i holds, by decreasing column: its higher neighbours, itself, its lower neighbours.
    # The k-th of the n_i pairs (i, high) of the sorted edge list goes to row i's slot
    # n_i - 1 - k, i.e. (row start + n_i + first pair of i) - 1 - (its index in the list).
    count = np.arange(len(low), dtype=np.int64)
    slot = (indptr[:-1] + np.cumsum(up_count))[low]
    slot -= 1
    slot -= count
    indices[slot] = high
    at = indptr[:-1] + up_count
    indices[at] = np.arange(n)
    data[at] *= diagonal
    order = np.argsort(high, kind="stable")  # lows ascending within each high
    # Likewise for the lower neighbours, after the diagonal: (row start + n_i + 1 + end of its lows) - 1 - index.
    slot = (indptr[:-1] + up_count + np.cumsum(low_count))[high[order]]
    slot -= count
    indices[slot] = low[order]
    del slot, order, count, low, high
    step = sp.csr_matrix((data, indices, indptr.astype(index)), shape=(n, n))
    used = np.bincount(faces.ravel(), minlength=n) > 0
    return AveragingOperator(step, _step_variance(vertices, step, inverse_degree, used))


def _step_variance(vertices, step, inverse_degree, used, rows_per_block=1 << 16):
    """Half the mean over the used vertices of each row's weighted squared edge lengths.

    Summed row by row in the rows' order (the diagonal adds 0), in blocks of rows, so that
    no array as long as all the entries is held.
    """
    n = len(vertices)
    per_vertex = np.zeros(n)
    for first in range(0, n, rows_per_block):
        last = min(n, first + rows_per_block)
        start, end = step.indptr[first], step.indptr[last]
        rows = np.repeat(np.arange(first, last), np.diff(step.indptr[first:last + 1]))
        difference = vertices[rows] - vertices[step.indices[start:end]]
        difference *= difference
        squared = (difference[:, 0] + difference[:, 1]) + difference[:, 2]  # np.sum's order over 3 terms
        squared *= inverse_degree[rows]
        per_vertex[first:last] = np.bincount(rows - first, weights=squared, minlength=last - first)
    per_vertex = per_vertex[used]
    return float(per_vertex.mean() / 2.0) if len(per_vertex) else 0.0


def _unit(vectors):
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)
