"""Closest points on triangles and on triangle meshes: the paper's method and the exact minimum.

Reusable by every kernel that needs point-to-surface queries (``distance``, contact,
thickness). Two layers:

* :func:`closest_point_on_triangles`: for paired points and triangles, the closest point
  on each triangle and its barycentric coordinates (Ericson, *Real-Time Collision
  Detection*, 2005, Section 5.1.5: classify the point into the Voronoi region of a vertex,
  an edge or the face, then project).
* :class:`TriangleMeshIndex`: spatial indices over one mesh, built once and queried many
  times, with the Grabner et al. (2007, Section 3.4) nearest-vertex method
  (:meth:`~TriangleMeshIndex.paper`, vectorized numpy) and the minimum over all
  triangles (:meth:`~TriangleMeshIndex.exact`: a bounding volume hierarchy picks the
  face, the point on it is computed here in float64). The hierarchy is libigl's AABB
  tree (float64, every platform) or, where it is installed, fcpw's (float32, faster;
  see :mod:`cartpipe.geometry.accelerators`).

Examples
--------
>>> import numpy as np
>>> vertices = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
>>> index = TriangleMeshIndex(vertices, np.array([[0, 1, 2]]))
>>> found = index.exact(np.array([[0.25, 0.25, 2.0], [2.0, 0.0, 0.0]]))
>>> found.distance.tolist(), found.point.tolist()
([2.0, 1.0], [[0.25, 0.25, 0.0], [1.0, 0.0, 0.0]])
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cartpipe.geometry.accelerators import optional_module
from cartpipe.geometry.topology import boundary_vertex_mask, edge_report

#: Bound of :meth:`TriangleMeshIndex.exact`'s float32 face search (fcpw, :class:`_FcpwFaceSearch`):
#: a face nearer than the one found is nearer by at most this times (half extent of the mesh +
#: the distance). libigl's float64 search (:class:`_LibiglFaceSearch`) is within float64 rounding.
#: 2**-19: float32 rounding (2**-24) of the point and of the corners, and of the distance
#: arithmetic, with room to spare.
FLOAT32_SEARCH_SLACK = 2.0 ** -19
#: Faces narrower than this many float32 units (2**-24) of the mesh's half extent are
#: searched as their longest edge (:class:`_FcpwFaceSearch`): fcpw failed below 0.25-4 units.
SLIVER_WIDTH_UNITS = 16
#: Faces narrower than this fraction of their longest edge are searched as that edge by libigl
#: (:class:`_LibiglFaceSearch`), whose triangle test failed at 3e-15; the face found is then
#: at most this fraction of an edge length farther than the nearest.
LIBIGL_SLIVER_RELATIVE_WIDTH = 1e-9
# Candidate pairs evaluated at once: small enough for the temporaries to stay in cache.
PAIR_BUDGET = 1 << 15
# A triangle whose squared sine at corner a is at most this is treated as degenerate: its
# closest point is taken from its three edges (exact for zero area; for a near-degenerate
# sliver off by at most its width, below 1e-6 of its longest edge).
_SLIVER_SIN2 = 1e-12
# Below this, 1 - v - w is rounding of weights that sum to 1 on an edge (a few ulps of 1).
_WEIGHT_ROUNDING = 1e-15


def _dot(x, y):
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def _safe_inverse(values):
    return np.divide(1.0, values, out=np.zeros_like(values), where=values > 0)


@dataclass(frozen=True)
class _Triangles:
    """Per-triangle constants of Ericson's method in one (12, m) table, so a lookup is one gather.

    Rows: corner a (3), edge ab (3), edge ac (3), ab.ab, ab.ac, ac.ac.
    """

    table: np.ndarray

    @classmethod
    def from_corners(cls, a, b, c):
        table = np.empty((12, len(a)))
        table[0:3] = np.asarray(a, dtype=np.float64).T
        table[3:6] = np.asarray(b, dtype=np.float64).T
        table[3:6] -= table[0:3]
        table[6:9] = np.asarray(c, dtype=np.float64).T
        table[6:9] -= table[0:3]
        ab, ac = table[3:6], table[6:9]
        table[9], table[10], table[11] = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
        return cls(table)

    @classmethod
    def of_faces(cls, vertices_by_axis, corners):
        """The table of faces with corner indices ``corners`` ((n, 3)), from the (3, v) coordinates.

        The same numbers as :meth:`from_corners`, gathered axis by axis from contiguous rows
        straight into the table (no (n, 3) corner arrays and their transposes).
        """
        table = np.empty((12, len(corners)))
        for k in range(3):
            column = np.ascontiguousarray(corners[:, k])
            for axis in range(3):
                table[3 * k + axis] = vertices_by_axis[axis][column]
        table[3:6] -= table[0:3]
        table[6:9] -= table[0:3]
        ab, ac = table[3:6], table[6:9]
        table[9], table[10], table[11] = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
        return cls(table)

    def take(self, index):
        return _Triangles(self.table[:, index])

    a = property(lambda self: self.table[0:3])
    ab = property(lambda self: self.table[3:6])
    ac = property(lambda self: self.table[6:9])
    ab_ab = property(lambda self: self.table[9])
    ab_ac = property(lambda self: self.table[10])
    ac_ac = property(lambda self: self.table[11])

    def point(self, v, w):
        """The points with barycentric weights (1 - v - w, v, w), as a (3, n) array."""
        return self.a + self.ab * v + self.ac * w


def _segment_parameter(p, start, direction, length2):
    """Parameter in [0, 1] of the point of each segment closest to ``p`` ((3, n) arrays)."""
    return np.clip(_dot(p - start, direction) * _safe_inverse(length2), 0.0, 1.0)


def _weights(v, w):
    """(n, 3) weights ``(1 - v - w, v, w)``, with the first exactly 0 where it is only rounding.

    On edge bc, ``v = 1 - t`` and ``w = t`` leave ``1 - v - w`` at about +-5e-17 instead of 0;
    a closest point on an edge must read as on that edge (the tie rule of
    :meth:`TriangleMeshIndex.exact` looks for exact zeros), and weights are never negative.
    """
    first = 1.0 - v - w
    first[np.abs(first) < _WEIGHT_ROUNDING] = 0.0
    return np.column_stack([first, v, w])


def _barycentric_of_closest(p, tri: _Triangles):
    """Weights (v, w) of corners b and c of the closest point; corner a gets ``1 - v - w``.

    ``p`` is (3, n) and paired with the n triangles of ``tri``. Ericson's tests use
    d1..d6 = ab.(p-a), ac.(p-a), ab.(p-b), ac.(p-b), ab.(p-c), ac.(p-c), all derived from
    the first two and the triangle's Gram matrix, so only two dot products are per pair.
    """
    ap = p - tri.a
    d1, d2 = _dot(tri.ab, ap), _dot(tri.ac, ap)
    d3, d4 = d1 - tri.ab_ab, d2 - tri.ab_ac
    d5, d6 = d1 - tri.ab_ac, d2 - tri.ac_ac
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    bc_bc = tri.ab_ab - 2.0 * tri.ab_ac + tri.ac_ac
    gram = tri.ab_ab * tri.ac_ac - tri.ab_ac ** 2  # |ab x ac|^2 = va + vb + vc

    # Face region first, then the Voronoi regions overwrite it in reverse order of
    # Ericson's tests, so that the earliest test that holds wins as in his code.
    # His divisors d1 - d3, d2 - d6 and (d4 - d3) + (d5 - d6) are squared edge lengths.
    inverse_gram = _safe_inverse(gram)
    v, w = vb * inverse_gram, vc * inverse_gram
    t_bc = (d4 - d3) * _safe_inverse(bc_bc)
    regions = (
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 1.0 - t_bc, t_bc),  # edge bc
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), 0.0, d2 * _safe_inverse(tri.ac_ac)),  # edge ac
        ((d6 >= 0) & (d5 <= d6), 0.0, 1.0),  # vertex c
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), d1 * _safe_inverse(tri.ab_ab), 0.0),  # edge ab
        ((d3 >= 0) & (d4 <= d3), 1.0, 0.0),  # vertex b
        ((d1 <= 0) & (d2 <= 0), 0.0, 0.0),  # vertex a
    )
    for mask, v_region, w_region in regions:
        v = np.where(mask, v_region, v)
        w = np.where(mask, w_region, w)
    # Ericson's region tests assume a proper triangle (with a == b, "edge ab" holds for
    # every point), so degenerate ones are answered from their three edges instead.
    degenerate = np.flatnonzero(gram <= _SLIVER_SIN2 * tri.ab_ab * tri.ac_ac)
    if degenerate.size:
        v[degenerate], w[degenerate] = _barycentric_on_edges(p[:, degenerate], tri.take(degenerate))
    return v, w


def _barycentric_on_edges(p, tri: _Triangles):
    """Weights (v, w) of the closest point on the three edges of (degenerate) triangles."""
    bc = tri.ac - tri.ab
    t_ab = _segment_parameter(p, tri.a, tri.ab, tri.ab_ab)
    t_ac = _segment_parameter(p, tri.a, tri.ac, tri.ac_ac)
    t_bc = _segment_parameter(p, tri.a + tri.ab, bc, _dot(bc, bc))
    zero = np.zeros_like(t_ab)
    candidates = ((t_ab, zero), (zero, t_ac), (1.0 - t_bc, t_bc))
    offsets = [tri.point(v, w) - p for v, w in candidates]
    best = np.argmin(np.stack([_dot(x, x) for x in offsets]), axis=0)
    return (np.choose(best, [v for v, _ in candidates]), np.choose(best, [w for _, w in candidates]))


def closest_point_on_triangles(points, a, b, c):
    """Closest point on each triangle ``(a[i], b[i], c[i])`` to ``points[i]``.

    Vectorized Ericson region method (Real-Time Collision Detection, Section 5.1.5).
    Degenerate triangles (zero area) are handled through their edges.

    Parameters
    ----------
    points : (n, 3) float ndarray
    a, b, c : (n, 3) float ndarray
        Triangle corners, paired row by row with ``points`` (broadcasting a single
        triangle of shape (1, 3) against many points works too).

    Returns
    -------
    closest : (n, 3) float ndarray
        The point of each triangle closest to its query point.
    barycentric : (n, 3) float ndarray
        Weights of corners a, b, c (non-negative, summing to 1); interpolate per-vertex
        data at the closest point with them.

    Examples
    --------
    >>> tri = [np.array([[0., 0, 0]]), np.array([[1., 0, 0]]), np.array([[0., 1, 0]])]
    >>> closest, weights = closest_point_on_triangles(np.array([[1., 1, 1]]), *tri)
    >>> closest.tolist(), weights.tolist()
    ([[0.5, 0.5, 0.0]], [[0.0, 0.5, 0.5]])
    """
    points = np.asarray(points, dtype=np.float64)
    n = max(len(points), len(a), len(b), len(c))
    p = np.ascontiguousarray(np.broadcast_to(points, (n, 3)).T)
    tri = _Triangles.from_corners(*(np.broadcast_to(x, (n, 3)) for x in (a, b, c)))
    v, w = _barycentric_of_closest(p, tri)
    closest = tri.point(v, w).T
    return closest, _weights(v, w)


@dataclass(frozen=True)
class ClosestPoints:
    """Closest points on a mesh for a set of query points (one row per query point).

    Attributes
    ----------
    distance : (n,) float ndarray
        Euclidean distance to the closest point found.
    point : (n, 3) float ndarray
        The closest point found.
    face : (n,) int ndarray
        Index of the mesh face holding it.
    barycentric : (n, 3) float ndarray
        Its weights with respect to that face's three corners.
    nearest_vertex : (n,) int ndarray or None
        Index of the mesh vertex nearest to the query point (vertex to vertex): set by the
        paper's method, whose search starts there, and by :meth:`TriangleMeshIndex.exact`
        when asked for; None otherwise.
    """

    distance: np.ndarray
    point: np.ndarray
    face: np.ndarray
    barycentric: np.ndarray
    nearest_vertex: np.ndarray

    def take(self, rows) -> "ClosestPoints":
        """The results for the query points ``rows`` (an index array), in that order."""
        return ClosestPoints(self.distance[rows], self.point[rows], self.face[rows], self.barycentric[rows],
                             None if self.nearest_vertex is None else self.nearest_vertex[rows])


class _Best:
    """The best closest point found so far for every query point (the paper's method)."""

    def __init__(self, nearest_vertex):
        n = len(nearest_vertex)
        self.d2, self.face = np.full(n, np.inf), np.zeros(n, dtype=np.int64)
        self.v, self.w = np.zeros(n), np.zeros(n)
        self.nearest_vertex = nearest_vertex

    def offer(self, point_ids, d2, face, v, w):
        """Per point, keep the nearest offered pair if it is strictly nearer than the best so far.

        ``point_ids`` must be grouped (all pairs of one point adjacent).
        """
        if point_ids.size == 0:
            return
        starts = np.flatnonzero(np.concatenate([[True], point_ids[1:] != point_ids[:-1]]))
        group_min = np.minimum.reduceat(d2, starts)
        hits = np.flatnonzero(d2 == np.repeat(group_min, np.diff(np.append(starts, len(d2)))))
        first = hits[np.concatenate([[True], point_ids[hits][1:] != point_ids[hits][:-1]])]
        chosen = first[d2[first] < self.d2[point_ids[first]]]
        rows = point_ids[chosen]
        self.d2[rows], self.face[rows] = d2[chosen], face[chosen]
        self.v[rows], self.w[rows] = v[chosen], w[chosen]


def _expand(start, count):
    """Concatenated ranges ``start[i] .. start[i] + count[i] - 1`` and the ``i`` of each entry."""
    first = np.cumsum(count) - count
    return np.arange(int(count.sum())) - np.repeat(first - start, count), np.repeat(np.arange(len(count)), count)


def _batches(sizes, budget):
    """Consecutive (lo, hi) slices of ``sizes`` whose sums stay near ``budget`` (at least one item each)."""
    ends = np.cumsum(sizes)
    cuts = np.searchsorted(ends, np.arange(budget, int(ends[-1]) if len(ends) else 0, budget), side="right")
    bounds = np.unique(np.concatenate([[0], cuts, [len(sizes)]]))
    return zip(bounds[:-1], bounds[1:])


def _face_search(vertices, faces, used_vertices):
    """The face search over ``faces``: fcpw's where fcpw is installed, libigl's everywhere else."""
    fcpw = optional_module("fcpw")
    if fcpw is not None:
        return _FcpwFaceSearch(fcpw, vertices, faces, used_vertices)
    return _LibiglFaceSearch(vertices, faces)


class _LibiglFaceSearch:
    """The face holding the closest point, over all faces: libigl's AABB tree, in float64.

    libigl (``igl.AABB``) has wheels for every platform cartpipe supports. Its search is
    float64 branch and bound over the faces' bounding boxes, multithreaded over the query
    points; it measures degenerate faces as what they are (``(i, j, j)`` as the segment
    from i to j, a face whose corners coincide as a point), so the face it returns holds
    the minimum up to float64 rounding. Its triangle test fails on slivers narrower than
    about 1e-14 of their length (it returned faces 0.1-0.9 mm too far at widths of
    1e-15-1e-14 mm over 3 mm), so faces narrower than :data:`LIBIGL_SLIVER_RELATIVE_WIDTH`
    of their longest edge are searched as that edge, and point-like ones as a point.
    Measured at 2 x 300k faces, both directions, trees included, on a 2-core machine at
    load 2.5: 1.4-1.5x the wall time of :class:`_FcpwFaceSearch` (1.4x its CPU time),
    0.97-1.04x Open3D's ``compute_distance``, and no faster in Morton order than in file
    order (it was 10-20 % faster at load 5-7). At a tie (the closest point on an edge or vertex shared by
    several faces: 80 % of the points of a noisy 300k-face layer) it may report another
    of the tied faces than fcpw does, at the same distance.

    Parameters
    ----------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
    """

    def __init__(self, vertices, faces):
        # Imported here: libigl's import takes 0.27 s, paid only when a search is built.
        import igl

        searched, point_like = _slivers_as_edges(vertices, faces, relative_width=LIBIGL_SLIVER_RELATIVE_WIDTH)
        searched[point_like] = searched[point_like, :1]
        self.vertices, self.searched = vertices, searched
        self.tree = igl.AABB()
        self.tree.init(vertices, searched)

    def nearest_faces(self, points):
        """Index of the face nearest to every point ((n, 3) float64 array)."""
        _, face, _ = self.tree.squared_distance(self.vertices, self.searched, points)
        if len(face) and face.min() < 0:
            raise ValueError("libigl's closest-point search found no face for some points")
        return face.astype(np.int64, copy=False)


class _FcpwFaceSearch:
    """The face holding the closest point, over all faces: fcpw's BVH, in float32.

    fcpw (Sawhney, "Fastest Closest Points in the West") builds its vectorized bounding
    volume hierarchy 3x faster than libigl's AABB tree (0.07-0.1 s against 0.3 s at 300k
    faces) and answers 150k queries 1.5x faster. It works in float32, so coordinates are
    taken relative to the centre of the used vertices' bounding box; the face it picks
    is then the closest up to float32 rounding: another face can be nearer by at most
    :data:`FLOAT32_SEARCH_SLACK` times (the mesh's half extent + the distance), 1e-4 mm
    at 50 mm; measured at most 2e-6 mm on 300k-face specimens, at near ties of adjacent
    faces.

    fcpw's triangle test fails on faces that are degenerate in float32 (it returned a
    face 0.15 mm too far for slivers narrower than 0.25 float32 units of the half extent;
    it was right from 8 units up). So faces are searched by what they are in float32:

    * points (all corners coincide): a k-d tree answers them;
    * slivers, narrower than :data:`SLIVER_WIDTH_UNITS` float32 units of the half extent
      (a width of ``2**-20`` half extents, inside the slack): fcpw searches their
      longest edge, a segment, which is at most that width farther than the sliver;
    * the rest: fcpw's triangles.

    The distance to the face found is then always measured on the face itself, in float64.

    Parameters
    ----------
    fcpw : module
        The fcpw module (an optional import, :func:`~cartpipe.geometry.accelerators.optional_module`).
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
    used_vertices : (k,) int ndarray
        The vertices the faces use: the others neither shift nor scale the float32 frame.
    """

    def __init__(self, fcpw, vertices, faces, used_vertices):
        self.fcpw = fcpw
        self.vertices, self.faces = vertices, faces
        used = vertices if len(used_vertices) == len(vertices) else vertices[used_vertices]
        low, high = used.min(axis=0), used.max(axis=0)
        self.centre = 0.5 * (low + high)
        # In Fortran order, as fcpw takes it (and its columns contiguous for the sliver scan).
        shifted = np.asfortranarray(vertices - self.centre, dtype=np.float32)
        searched, point_like = _as_fcpw_sees_them(shifted, faces, float((high - low).max()) / 2)
        self.point_faces = np.flatnonzero(point_like)
        self.triangle_faces = np.flatnonzero(~point_like) if len(self.point_faces) else np.arange(len(faces))
        self.scene = None
        if len(self.triangle_faces):
            self.scene = self.fcpw.scene_3D()
            self.scene.set_object_count(1)
            self.scene.set_object_vertices(np.asfortranarray(shifted), 0)
            triangles = searched[self.triangle_faces] if len(self.point_faces) else searched
            self.scene.set_object_triangles(np.asfortranarray(triangles, dtype=np.int32), 0)
            self.scene.build(self.fcpw.aggregate_type.bvh_longest_axis_center, True)
        self.point_tree = None
        if len(self.point_faces):
            # Imported here: scipy.spatial's import takes 0.15 s, paid only by meshes with point-like faces.
            from scipy.spatial import cKDTree

            self.point_tree = cKDTree(vertices[faces[self.point_faces, 0]])

    def nearest_faces(self, points):
        """Index of the face nearest to every point ((n, 3) float64 array)."""
        face = np.zeros(len(points), dtype=np.int64)
        if self.scene is not None:
            found = self.fcpw.interaction_3D_list()
            self.scene.find_closest_points(np.asfortranarray(points - self.centre, dtype=np.float32),
                                           np.full(len(points), np.inf, dtype=np.float32), found)
            local = np.fromiter((hit.primitive_index for hit in found), dtype=np.int64, count=len(points))
            if (local < 0).any():
                raise ValueError("fcpw's closest-point search found no face for some points")
            face = self.triangle_faces[local]
        if self.point_tree is not None:
            distance, nearest = self.point_tree.query(points)
            closer = np.ones(len(points), dtype=bool)
            if self.scene is not None:
                on_face, _ = closest_point_on_triangles(points, *(self.vertices[self.faces[face, i]] for i in range(3)))
                closer = distance < np.linalg.norm(on_face - points, axis=1)
            face[closer] = self.point_faces[nearest[closer]]
        return face


def _as_fcpw_sees_them(shifted, faces, half_extent):
    """Faces as fcpw should search them, and which ones are points (see :class:`_FcpwFaceSearch`).

    Returns the (m, 3) faces with every sliver (narrower than :data:`SLIVER_WIDTH_UNITS`
    float32 units of the half extent) replaced by its longest edge ``(i, j, j)``, and an
    (m,) bool mask of the faces whose corners coincide in float32.
    """
    return _slivers_as_edges(shifted, faces, max_width=SLIVER_WIDTH_UNITS * half_extent * 2.0 ** -24)


def _slivers_as_edges(coordinates, faces, max_width=0.0, relative_width=0.0):
    """Faces with every sliver replaced by its longest edge ``(i, j, j)``, and which faces are points.

    A sliver is a face whose width (twice its area over its longest edge) is at most
    ``max(max_width, relative_width * longest edge)`` without being a point; searching its
    longest edge instead finds a point at most that width farther. Computed one coordinate
    at a time on 1-D arrays (5x faster than on (m, 3, 3) corners).

    Returns
    -------
    searched : (m, 3) int ndarray
    point_like : (m,) bool ndarray
        The faces whose three corners coincide.
    """
    # Contiguous columns: 1-D gathers from contiguous arrays are 2.5x faster than from strided ones.
    by_axis, corner_columns = np.ascontiguousarray(coordinates.T), np.ascontiguousarray(faces.T)
    corner = [[coordinate[column] for column in corner_columns] for coordinate in by_axis]  # [axis][corner]
    edge = [[axis[(k + 1) % 3] - axis[k] for axis in corner] for k in range(3)]  # edge k: corner k -> k + 1
    length2 = [sum(component * component for component in edge[k]) for k in range(3)]
    u, w = edge[0], [-component for component in edge[2]]  # corner 0 -> 1 and corner 0 -> 2
    cross2 = sum((u[i] * w[j] - u[j] * w[i]) ** 2 for i, j in ((1, 2), (2, 0), (0, 1)))
    longest2 = np.maximum.reduce(length2)
    point_like = longest2 == 0
    # width = 2 area / longest edge = |cross| / |longest edge|. cross2 >= 0, so with one of the
    # two widths 0 its test (cross2 <= 0) is implied by the other's and is skipped.
    if relative_width == 0:
        thin = cross2 <= max_width ** 2 * longest2
    elif max_width == 0:
        thin = cross2 <= relative_width ** 2 * longest2 ** 2
    else:
        thin = (cross2 <= max_width ** 2 * longest2) | (cross2 <= relative_width ** 2 * longest2 ** 2)
    rows = np.flatnonzero(thin & ~point_like)
    searched = faces.copy()
    if rows.size:
        longest = np.argmax(np.stack([squared[rows] for squared in length2]), axis=0)
        start, stop = faces[rows, longest], faces[rows, (longest + 1) % 3]
        searched[rows] = np.column_stack([start, stop, stop])
    return searched, point_like


class TriangleMeshIndex:
    """Spatial indices over one triangle mesh for nearest-vertex and closest-point queries.

    Build once per mesh and query as often as needed; each index is built on first use:
    a bounding volume hierarchy over the triangles, whose branch-and-bound search
    finds the face of the closest point over all triangles (libigl's,
    :class:`_LibiglFaceSearch`, or fcpw's where installed, :class:`_FcpwFaceSearch`), and
    libigl's AABB tree (``igl.AABB``) over the vertices, for the nearest vertex and the
    paper's method. Query points are processed in Morton (Z-curve) order, so
    consecutive queries descend the same branches (25 % faster than file order at 300k
    points, 2.5x faster than random order); results come back in the caller's order.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face. Vertices no face uses are ignored (never reported nearest).
        Degenerate faces are allowed: a face ``(i, j, j)`` is the segment from i to j.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> index = TriangleMeshIndex(v, np.array([[0, 1, 2], [1, 3, 2]]))
    >>> index.exact(np.array([[0.9, 0.9, 0.5]])).face.tolist()
    [1]
    """

    def __init__(self, vertices, faces):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).reshape(-1, 3))
        if len(self.faces) == 0:
            raise ValueError("a mesh without faces has no closest points")

    @cached_property
    def _used_vertices(self):
        return np.flatnonzero(np.bincount(self.faces.ravel(), minlength=len(self.vertices)))

    @cached_property
    def _vertex_tree(self):
        # Imported here: libigl's import takes 0.27 s, paid only by the kernels that need
        # nearest vertices (the distance kernel, the paper's method).
        import igl

        # The vertices as point elements of an AABB tree: from points a few mm off a
        # dense surface it finds the nearest vertex 4x faster than scipy's cKDTree (0.3 s
        # against 1.2 s for 150k points at 300k faces), whose leaves all lie in the surface.
        elements = np.ascontiguousarray(self._used_vertices[:, None])
        tree = igl.AABB()
        tree.init(self.vertices, elements)
        return tree, elements

    @cached_property
    def _face_search(self):
        return _face_search(self.vertices, self.faces, self._used_vertices)

    @cached_property
    def _faces_around_vertices(self):
        """For the paper's method: faces around vertex v are ``faces[start[v]:][:count[v]]``."""
        corners = self.faces.ravel()
        count = np.bincount(corners, minlength=len(self.vertices))
        return np.argsort(corners, kind="stable") // 3, np.cumsum(count) - count, count

    @cached_property
    def _vertices_by_axis(self):
        return np.ascontiguousarray(self.vertices.T)

    @cached_property
    def _triangles(self):
        return _Triangles.of_faces(self._vertices_by_axis, self.faces)

    # Queries -------------------------------------------------------------------
    def nearest_vertices(self, points):
        """Distance to, and index of, the nearest vertex (used by a face) for every point.

        Returns
        -------
        distance : (n,) float ndarray
        index : (n,) int ndarray
            Indices into the mesh's ``vertices``.
        """
        order, sorted_points = _along_the_curve(points)
        distance, index = np.empty(len(order)), np.empty(len(order), dtype=np.int64)
        distance[order], index[order] = self._nearest_vertices_in_order(sorted_points)
        return distance, index

    def _nearest_vertices_in_order(self, sorted_points):
        tree, elements = self._vertex_tree
        squared, element, _ = tree.squared_distance(self.vertices, elements, sorted_points)
        return np.sqrt(squared), self._used_vertices[element]

    def closest_points(self, points, method="exact") -> ClosestPoints:
        """Closest points by ``method``: ``"exact"`` (:meth:`exact`) or ``"paper"`` (:meth:`paper`)."""
        if method == "exact":
            return self.exact(points)
        if method == "paper":
            return self.paper(points)
        raise ValueError(f"method must be 'exact' or 'paper', got {method!r}")

    def paper(self, points) -> ClosestPoints:
        """Grabner et al. (2007) Section 3.4: the best point on the faces around the nearest vertex.

        Finds the mesh vertex nearest to each point, then the closest point over the
        triangles (and so the edges) that share that vertex. As the paper's Fig. 5 admits,
        a triangle that passes close to the point while all its corners are far away is
        missed, so the distance can be too large.

        Parameters
        ----------
        points : (n, 3) float ndarray

        Returns
        -------
        ClosestPoints
        """
        order, sorted_points = _along_the_curve(points)
        _, nearest = self._nearest_vertices_in_order(sorted_points)
        best = _Best(nearest)
        vertex_faces, vertex_start, vertex_count = self._faces_around_vertices
        count = vertex_count[nearest]
        for lo, hi in _batches(count, PAIR_BUDGET):
            position, owner = _expand(vertex_start[nearest[lo:hi]], count[lo:hi])
            point_ids = lo + owner
            face = vertex_faces[position]
            p = np.ascontiguousarray(sorted_points[point_ids].T)
            tri = self._triangles.take(face)
            v, w = _barycentric_of_closest(p, tri)
            offset = tri.point(v, w) - p
            best.offer(point_ids, _dot(offset, offset), face, v, w)
        point = self._triangles.take(best.face).point(best.v, best.w).T
        barycentric = _weights(best.v, best.w)
        return _found(sorted_points, point, best.face, barycentric, nearest).take(_inverse(order))

    def exact(self, points, with_nearest_vertex=False) -> ClosestPoints:
        """The closest point over all triangles, for every point.

        A bounding volume hierarchy finds the face (libigl's in float64,
        :class:`_LibiglFaceSearch`, or fcpw's in float32 where fcpw is installed,
        :class:`_FcpwFaceSearch`); the point and its barycentric weights on that face are
        computed here in float64 with :func:`closest_point_on_triangles`, so that
        ``distance``, ``point`` and ``barycentric`` agree exactly with each other and with
        :meth:`paper` where both choose the same face. With fcpw, at a near tie another
        face may be nearer by float32 rounding of the coordinates (see
        :data:`FLOAT32_SEARCH_SLACK`; measured: at most 2e-6 mm, at 0.1-3 % of the points
        of 300k-face specimens).

        Parameters
        ----------
        points : (n, 3) float ndarray
        with_nearest_vertex : bool
            Also find the nearest vertex (a second tree search, 0.2-0.3 s per 150k points
            at 300k faces); by default ``nearest_vertex`` is None.

        Returns
        -------
        ClosestPoints
        """
        order, sorted_points = _along_the_curve(points)
        face = self._face_search.nearest_faces(sorted_points)
        nearest = self._nearest_vertices_in_order(sorted_points)[1] if with_nearest_vertex else None
        # closest_point_on_triangles on the faces found, with the table gathered axis by axis.
        tri = _Triangles.of_faces(self._vertices_by_axis, self.faces[face])
        v, w = _barycentric_of_closest(np.ascontiguousarray(sorted_points.T), tri)
        point, barycentric = tri.point(v, w).T, _weights(v, w)
        face, point, barycentric = self._first_of_the_tied_faces(sorted_points, face, point, barycentric)
        return _found(sorted_points, point, face, barycentric, nearest).take(_inverse(order))

    @cached_property
    def _fan_minimum(self):
        """For the tie rule: the smallest index of the faces around each used vertex (0 for unused ones).

        One scatter of the face indices (``np.minimum.at``, 15x cheaper than sorting the corners
        into :attr:`_faces_around_vertices`).
        """
        smallest = np.full(len(self.vertices), np.iinfo(np.int64).max)
        np.minimum.at(smallest, self.faces.ravel(), np.repeat(np.arange(len(self.faces)), 3))
        smallest[smallest == np.iinfo(np.int64).max] = 0
        return smallest

    def _faces_around(self, anchor):
        """The faces around each vertex of ``anchor``: (face, row of ``anchor``) pairs.

        From :attr:`_faces_around_vertices` when it is built (the paper's method), else from the
        corners of the few faces that touch ``anchor`` (the tie rule asks for a few percent of the
        vertices: no sort of all the corners).
        """
        if "_faces_around_vertices" in self.__dict__:
            vertex_faces, vertex_start, vertex_count = self._faces_around_vertices
        else:
            corners = self.faces.ravel()
            wanted = np.zeros(len(self.vertices), dtype=bool)
            wanted[anchor] = True
            hits = np.flatnonzero(wanted[corners])
            hit_vertex = corners[hits]
            vertex_count = np.bincount(hit_vertex, minlength=len(self.vertices))
            vertex_start = np.cumsum(vertex_count) - vertex_count
            vertex_faces = hits[np.argsort(hit_vertex, kind="stable")] // 3
        position, owner = _expand(vertex_start[anchor], vertex_count[anchor])
        return vertex_faces[position], owner

    def _first_of_the_tied_faces(self, points, face, point, barycentric):
        """At a closest point on a vertex or an edge, the face reported is chosen by a rule, not by the search.

        Where the closest point lies on a vertex or an edge, every face sharing that feature
        whose Voronoi region of the feature holds the query point is at the same distance,
        and which one a BVH returns depends on the library (libigl and fcpw differ at most
        such ties; on a noisy scan 98 % of the closest points lie on a vertex or an edge).
        Callers read the face (trimming: its normal, whether it is still present), so the
        choice must not depend on the library: the tied face with the smallest index. The
        point stays; its barycentric weights are those of the chosen face.

        At a vertex that is the closest point over the whole mesh, every face around it is
        tied (each holds the vertex, and none is nearer), so the smallest face around the
        vertex wins when the query point is in its region: one test per point for the 90 %
        of a noisy scan's points that are closest to a vertex. Edges, and the few vertices
        where it is not (a float32 pick a rounding away from the minimum), test every face
        around the feature.
        """
        first_zero = barycentric[:, 0] == 0.0
        any_zero = first_zero | (barycentric[:, 1] == 0.0) | (barycentric[:, 2] == 0.0)
        rows = np.flatnonzero(any_zero)
        if rows.size == 0:
            return face, point, barycentric
        weights = barycentric[rows]
        weight_zero = weights == 0.0
        corners = self.faces[face[rows]]
        on_feature = ~weight_zero
        k = np.arange(len(rows))
        # The feature's first corner anchors the candidates (its fan of faces); on an edge
        # the other endpoint must be a corner of the candidate too.
        first = np.argmax(on_feature, axis=1)
        anchor = corners[k, first]
        at_vertex = on_feature.sum(axis=1) == 1
        winner = np.full(len(rows), -1, dtype=np.int64)
        vertex_rows = np.flatnonzero(at_vertex)
        smallest = self._fan_minimum[anchor[vertex_rows]]
        in_region = self._in_region_of_vertex(points[rows[vertex_rows]] - point[rows[vertex_rows]],
                                              anchor[vertex_rows], smallest)
        winner[vertex_rows[in_region]] = smallest[in_region]
        rest = np.flatnonzero(winner < 0)
        if rest.size:
            winner[rest] = self._smallest_tied_face(points[rows[rest]], point[rows[rest]], anchor[rest],
                                                   corners[rest], on_feature[rest], first[rest], face[rows[rest]])
        moved = np.flatnonzero(winner != face[rows])
        if moved.size == 0:
            return face, point, barycentric
        face, barycentric = face.copy(), barycentric.copy()
        changed = rows[moved]
        new_corners = self.faces[winner[moved]]
        old_corners, old_weights = corners[moved], weights[moved]
        # A vertex's weight goes to its first corner in the chosen face (a degenerate face
        # can name a vertex twice).
        first_use = [np.ones(len(new_corners), dtype=bool), new_corners[:, 1] != new_corners[:, 0],
                     (new_corners[:, 2] != new_corners[:, 0]) & (new_corners[:, 2] != new_corners[:, 1])]
        barycentric[changed] = np.stack(
            [first_use[j] * (old_weights * (old_corners == new_corners[:, [j]])).sum(axis=1) for j in range(3)],
            axis=1)
        face[changed] = winner[moved]
        return face, point, barycentric

    def _in_region_of_vertex(self, offset, vertex, candidate):
        """Whether points at ``offset`` from ``vertex`` lie in its region of face ``candidate``.

        They do when no edge of the face leaving the vertex points towards them.
        """
        corners = self.faces[candidate]
        inside = np.ones(len(offset), dtype=bool)
        for corner in range(3):
            other = corners[:, corner]
            direction = self.vertices[other] - self.vertices[vertex]
            inside &= (other == vertex) | ~(_dot(direction.T, offset.T) > 0.0)
        return inside

    def _smallest_tied_face(self, points, point, anchor, corners, on_feature, first, searched):
        """The smallest face around each feature whose region of it holds the point (see the tie rule)."""
        k = np.arange(len(points))
        rest = on_feature.copy()
        rest[k, first] = False
        on_edge = rest.any(axis=1)
        other = np.where(on_edge, corners[k, np.argmax(rest, axis=1)], -1)
        candidate, owner = self._faces_around(anchor)
        candidate_corners = self.faces[candidate]
        holds_edge = (candidate_corners == other[owner][:, None]).any(axis=1)
        keep = ~on_edge[owner] | holds_edge
        candidate, owner, candidate_corners = candidate[keep], owner[keep], candidate_corners[keep]
        offset = (points - point)[owner]
        # The query point is in the feature's region of the candidate when no edge of the
        # candidate leaving the feature points towards it (on an edge: the candidate's third
        # corner; at a vertex: both other corners).
        at = self.vertices[anchor[owner]]
        towards = np.zeros(len(candidate), dtype=bool)
        for corner in range(3):
            vertex = candidate_corners[:, corner]
            is_feature = (vertex == anchor[owner]) | (vertex == other[owner])
            direction = self.vertices[vertex] - at
            towards |= ~is_feature & (_dot(direction.T, offset.T) > 0.0)
        # Per row: the smallest candidate index in the region (the searched face always is).
        none = np.iinfo(np.int64).max
        winner = np.full(len(points), none)
        np.minimum.at(winner, owner, np.where(~towards, candidate, none))
        return np.where(winner < none, winner, searched)


def _inverse(order):
    """The inverse of a permutation (a scatter: 10x faster than argsort at 150k)."""
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    return inverse


def _found(points, point, face, barycentric, nearest_vertex) -> ClosestPoints:
    return ClosestPoints(distance=np.linalg.norm(point - points, axis=1), point=point, face=face,
                         barycentric=barycentric, nearest_vertex=nearest_vertex)


_MORTON_BITS = 21  # per axis: 3 x 21 bits fit a uint64


def _morton_code(cells):
    """Interleave the bits of (n, 3) non-negative integer cells (< 2**21 per axis) into Z-order codes."""
    code = np.zeros(len(cells), dtype=np.uint64)
    for axis in range(3):
        x = np.minimum(cells[:, axis].astype(np.uint64), np.uint64(2 ** _MORTON_BITS - 1))
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                            (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            x = (x | (x << np.uint64(shift))) & np.uint64(mask)
        code |= x << np.uint64(axis)
    return code


def _along_the_curve(points):
    """The permutation putting ``points`` in Morton order, and the points in that order (C-contiguous)."""
    points = np.asarray(points, dtype=np.float64)
    if not np.isfinite(points).all():
        raise ValueError("closest points asked for non-finite points (NaN or infinite coordinates)")
    order = _morton_order(points)
    return order, np.ascontiguousarray(points[order])


def _morton_order(points):
    """Permutation putting points in Z-curve order (neighbours in space become neighbours in memory)."""
    if len(points) == 0:
        return np.arange(0)
    low = points.min(axis=0)
    extent = float((points.max(axis=0) - low).max())  # np.ptp, without a second minimum
    if not extent > 0:
        return np.arange(len(points))
    scale = (2.0 ** _MORTON_BITS - 1) / extent
    return np.argsort(_morton_code(((points - low) * scale).astype(np.uint64)), kind="stable")


# Barycentric tolerance for "the closest point lies on a boundary edge or vertex".
BOUNDARY_TOLERANCE = 1e-9


def closest_points_on_mesh(points, vertices, faces, method="exact") -> ClosestPoints:
    """Closest point on a triangle mesh to every point.

    Parameters
    ----------
    points : (n, 3) float ndarray
    vertices : (v, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face.
    method : {"exact", "paper"}
        ``"exact"``: the minimum over all triangles (a BVH face search, float64
        distance; see :meth:`cartpipe.geometry.closest_point.TriangleMeshIndex.exact`). ``"paper"``: Grabner et
        al.'s nearest vertex, then the triangles around it; can overestimate (their Fig. 5).

    Returns
    -------
    ClosestPoints
        ``distance``, ``point``, ``face`` and ``barycentric`` per point (and, for
        ``"paper"``, ``nearest_vertex``).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [4, 0, 0], [0, 4, 0]])
    >>> found = closest_points_on_mesh(np.array([[1., 1, 3]]), v, np.array([[0, 1, 2]]))
    >>> found.distance, found.point
    (array([3.]), array([[1., 1., 0.]]))
    """
    return TriangleMeshIndex(vertices, faces).closest_points(points, method)


def closest_on_boundary(faces, n_vertices, closest_face, barycentric, tolerance=BOUNDARY_TOLERANCE, edges=None,
                        boundary_vertices=None):
    """Whether each closest point lies on the boundary (an open border or hole rim) of its mesh.

    A closest point is on the boundary when it is on a boundary edge of its face (the
    barycentric weight of the opposite corner is at most ``tolerance``) or at a boundary
    vertex (that corner's weight is at least ``1 - tolerance``); the vertex test catches
    points at a boundary vertex reported on a face whose own edges there are interior.

    Parameters
    ----------
    faces : (m, 3) int ndarray
        The mesh the closest points lie on.
    n_vertices : int
    closest_face : (n,) int ndarray
    barycentric : (n, 3) float ndarray
        Weights of the closest points with respect to their faces' corners.
    tolerance : float
        Relative (barycentric) tolerance.
    edges : cartpipe.geometry.topology.EdgeReport, optional
        The :func:`~cartpipe.geometry.topology.edge_report` of ``faces``, when the caller has it.
    boundary_vertices : (n_vertices,) bool ndarray, optional
        :func:`~cartpipe.geometry.topology.boundary_vertex_mask` of ``faces``, when the caller
        has it (``Mesh.boundary_vertex_mask``).

    Returns
    -------
    (n,) bool ndarray

    Examples
    --------
    >>> closest_on_boundary(np.array([[0, 1, 2]]), 3, np.array([0, 0]),
    ...                     np.array([[0.2, 0.3, 0.5], [0.5, 0.5, 0.0]]))
    array([False,  True])
    """
    faces = np.asarray(faces, dtype=np.int64)
    edges = edges or edge_report(faces)
    if boundary_vertices is None:
        boundary_vertices = boundary_vertex_mask(faces, n_vertices, edges)
    corners = faces[closest_face]
    boundary_edge = edges.boundary_edge.reshape(3, -1)
    # directed_edges order: edges (0,1), (1,2), (2,0) of every face, i.e. opposite corners 2, 0, 1.
    # Column by column: 1-D gathers and tests, without (n, 3) temporaries.
    found = np.zeros(len(closest_face), dtype=bool)
    for edge, opposite in ((0, 2), (1, 0), (2, 1)):
        found |= boundary_edge[edge][closest_face] & (barycentric[:, opposite] <= tolerance)
    for corner in range(3):
        found |= boundary_vertices[corners[:, corner]] & (barycentric[:, corner] >= 1.0 - tolerance)
    return found


