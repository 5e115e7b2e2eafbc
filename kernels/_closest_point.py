"""Closest points on triangles and on triangle meshes, vectorized and certified exact.

Reusable by every kernel that needs point-to-surface queries (``distance``, contact,
thickness). Two layers:

* :func:`closest_point_on_triangles`: for paired points and triangles, the closest point
  on each triangle and its barycentric coordinates (Ericson, *Real-Time Collision
  Detection*, 2005, Section 5.1.5: classify the point into the Voronoi region of a vertex,
  an edge or the face, then project).
* :class:`TriangleMeshIndex`: spatial indices over one mesh, built once and queried many
  times, with the Grabner et al. (2007, Section 3.4) nearest-vertex method
  (:meth:`~TriangleMeshIndex.paper`) and the true minimum over all triangles
  (:meth:`~TriangleMeshIndex.exact`).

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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

# Candidate pairs evaluated at once: small enough for the temporaries to stay in cache.
PAIR_BUDGET = 1 << 15
# A triangle whose squared sine at corner a is at most this is treated as degenerate: its
# closest point is taken from its three edges (exact for zero area; for a near-degenerate
# sliver off by at most its width, below 1e-6 of its longest edge).
_SLIVER_SIN2 = 1e-12
# Relative slack on pruning bounds so that rounding can only keep extra candidates.
_BOUND_SLACK = 1e-9
# Neighbours per certified query in the first round; uncertified points retry with x4.
_FIRST_K = 16
# Groups of at most this many triangles (on average, per level) get boxes fitted to the
# triangles themselves; above, fitting to the children's boxes builds 3x faster at 300k faces.
_EXACT_BOX_FACES = 1024
# Points per leaf of the vertex k-d tree: queries from a few mm off a dense surface visit
# many leaves, and larger leaves cut the traversal (2.2 s -> 0.8 s for 150k points at 16 -> 128).
_VERTEX_LEAF_SIZE = 128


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
    return closest, np.column_stack([1.0 - v - w, v, w])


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
    nearest_vertex : (n,) int ndarray
        Index of the mesh vertex nearest to the query point (vertex to vertex).
    """

    distance: np.ndarray
    point: np.ndarray
    face: np.ndarray
    barycentric: np.ndarray
    nearest_vertex: np.ndarray

    def take(self, rows) -> "ClosestPoints":
        """The results for the query points ``rows`` (an index array), in that order."""
        return ClosestPoints(self.distance[rows], self.point[rows], self.face[rows],
                             self.barycentric[rows], self.nearest_vertex[rows])


class _Best:
    """The best closest point found so far for every query point."""

    def __init__(self, d2, face, v, w, nearest_vertex):
        self.d2, self.face, self.v, self.w = d2, face, v, w
        self.nearest_vertex = nearest_vertex

    @classmethod
    def none_yet(cls, nearest_vertex):
        n = len(nearest_vertex)
        return cls(np.full(n, np.inf), np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n), nearest_vertex)

    @classmethod
    def starting_from(cls, found: ClosestPoints, face_number):
        """From earlier results; ``face_number`` maps their face ids to the index's numbering."""
        return cls(np.asarray(found.distance, dtype=np.float64) ** 2, face_number[found.face],
                   np.array(found.barycentric[:, 1], dtype=np.float64),
                   np.array(found.barycentric[:, 2], dtype=np.float64), found.nearest_vertex)

    @property
    def distance(self):
        return np.sqrt(self.d2)

    def distance_of(self, rows):
        return np.sqrt(self.d2[rows])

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


@dataclass(frozen=True)
class _Level:
    """One level of the bounding hierarchy: groups of triangles, each inside an oriented box.

    Group g is the union of its children ``child_start[g] .. child_start[g] +
    child_count[g] - 1``: triangles for the first level, groups of the level below for the
    others. Its box is aligned with the group's mean normal, so on a smooth surface it is
    thin. ``table``
    rows: box centre (3), box axes (3 x 3, the first is the mean normal), half-extents
    along them (3), radius of the ball around the centre holding the group (1).
    """

    table: np.ndarray
    child_start: np.ndarray
    child_count: np.ndarray

    @property
    def center(self):
        return self.table[0:3]

    @property
    def radius(self):
        return self.table[15]

    def box_corners(self):
        """The 8 corners of every box, as a tuple of 8 (K, 3) arrays."""
        t = self.table
        half_axes = [(t[3 + 3 * j:6 + 3 * j] * t[12 + j]).T for j in range(3)]
        center = t[0:3].T
        return tuple(center + sx * half_axes[0] + sy * half_axes[1] + sz * half_axes[2]
                     for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1))

    def lower_bound(self, p, group):
        """Distance from points ``p`` ((3,) + group.shape) to the box of their group.

        The box holds every triangle of the group, so this never exceeds the distance to
        any of them. Returns it with the group radii (the scale of its rounding error).
        """
        g = self.table[:, group]
        offset = [p[i] - g[i] for i in range(3)]
        total = np.zeros_like(offset[0])
        for j in range(3):
            along = offset[0] * g[3 + 3 * j]
            along += offset[1] * g[4 + 3 * j]
            along += offset[2] * g[5 + 3 * j]
            np.abs(along, out=along)
            along -= g[12 + j]
            np.maximum(along, 0.0, out=along)
            along *= along
            total += along
        return np.sqrt(total, out=total), g[15]


@dataclass(frozen=True)
class _RadiusBand:
    """The groups of one level whose radius lies in one power-of-two band, with a tree of centres."""

    members: np.ndarray
    tree: cKDTree
    max_radius: float


def _radius_bands(level: _Level):
    """Split a level's groups by radius in powers of two above twice the median radius.

    The certified search pads every query by the largest radius of the band it searches,
    so a few large groups (around hole fills or long stitching triangles) must not pad
    the search among the many ordinary ones.
    """
    radius = level.radius
    reference = max(float(np.median(radius)), float(radius.max()) * 1e-12, np.finfo(float).tiny)
    band = np.maximum(0, np.ceil(np.log2(np.maximum(radius, reference) / (2.0 * reference))))
    bands = []
    for value in np.unique(band):
        members = np.flatnonzero(band == value)
        bands.append(_RadiusBand(members, cKDTree(level.center[:, members].T), float(radius[members].max())))
    return sorted(bands, key=lambda b: -len(b.members))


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


def _may_beat(lower_bound, best, scale):
    """Whether a candidate with this lower bound might be closer than ``best`` (rounding-safe)."""
    return lower_bound <= best + _BOUND_SLACK * (best + scale)


class TriangleMeshIndex:
    """Spatial indices over one triangle mesh for nearest-vertex and closest-point queries.

    Build once per mesh and query as often as needed. Faces are sorted along a Morton
    (Z-order) curve of their centroids; the cells of a voxel octree over that curve group
    them into a hierarchy (about ``leaf_size`` triangles per group at the first level,
    about four times more per level above on a surface), each group bounded by an oriented
    box. Query points are processed in Morton order too, so gathers stay in cache; results
    come back in the caller's order and with the caller's face numbers.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face. Vertices no face uses are ignored (never reported nearest).
    leaf_size : int
        Target number of triangles per first-level group (4 was fastest on 300k-face
        layer specimens; 8 costs 15% more, 2 10% more).
    threads : int
        Threads for the certified search of :meth:`exact` (query points split into
        contiguous blocks). More threads cut the wall time on an idle machine but each
        keeps its own allocator arena (about +70 MB at 300k faces), so the default is 1.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> index = TriangleMeshIndex(v, np.array([[0, 1, 2], [1, 3, 2]]))
    >>> index.exact(np.array([[0.9, 0.9, 0.5]])).face.tolist()
    [1]
    """

    def __init__(self, vertices, faces, leaf_size=4, threads=1):
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            raise ValueError("a mesh without faces has no closest points")
        self.vertices, self.faces = vertices, faces
        self.threads = max(1, int(threads))
        self._used_vertices = np.unique(faces)
        self._vertex_tree = cKDTree(vertices[self._used_vertices], leafsize=_VERTEX_LEAF_SIZE)

        code = self._leaf_codes(vertices, faces, vertices[self._used_vertices], leaf_size)
        # Internally faces are numbered along the curve; _face_id maps back to the caller's.
        order = np.argsort(code, kind="stable")
        self._face_id = order
        faces, code = faces[order], code[order]
        a, b, c, centroid, radius = _corners(vertices, faces)
        normal = np.cross(b - a, c - a)

        corners = faces.ravel()
        # Faces around vertex v: _vertex_faces[_vertex_start[v]:][:_vertex_count[v]].
        self._vertex_faces = np.argsort(corners, kind="stable") // 3
        self._vertex_count = np.bincount(corners, minlength=len(vertices))
        self._vertex_start = np.cumsum(self._vertex_count) - self._vertex_count

        self._triangles = _Triangles.from_corners(a, b, c)
        # Each triangle lies in the disk of its plane around its centroid (rows: centroid,
        # unit normal, radius): a cheap filter before the exact test.
        self._face_disks = np.vstack([centroid.T, _unit_rows(normal).T, radius])
        self._levels = self._build_levels((a, b, c), normal, code)
        self._bands = {}

    @staticmethod
    def _leaf_codes(vertices, faces, used_vertices, leaf_size):
        """Morton code of the voxel holding each centroid (voxel area ~ leaf_size triangles).

        An equilateral triangle of bounding radius r has area 1.3 r^2; using the radius
        rather than the area keeps the voxels sensible for degenerate faces (segments).
        """
        _, _, _, centroid, radius = _corners(vertices, faces)
        extent = float(np.ptp(used_vertices, axis=0).max())
        cell = max(np.sqrt(1.3 * leaf_size) * float(np.median(radius)), extent / (2.0 ** _MORTON_BITS - 1),
                   np.finfo(float).tiny)
        return _morton_code(np.floor((centroid - centroid.min(axis=0)) / cell).astype(np.uint64))

    @staticmethod
    def _build_levels(corners, normal, code):
        """Octree levels over the sorted codes; ``levels[0]`` groups triangles, ``levels[j]`` groups ``levels[j-1]``.

        A voxel twice as wide (1 bit per axis) is a run of equal leading code bits; a
        fan-out of about 4 on a surface cost 25% less in queries than 16 (4 times as wide).
        Boxes of groups of up to _EXACT_BOX_FACES triangles are fitted to the triangles'
        corners; larger groups' boxes to their children's box corners (a box holding those
        corners holds the children's boxes, being convex, and so their triangles), which is
        looser but much cheaper to build and barely matters at that size.
        """
        levels = []
        child_face_start = np.arange(len(code))
        for shift in range(0, 3 * _MORTON_BITS + 1, 3):
            key = code >> np.uint64(shift)
            face_start = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
            if levels and len(face_start) == len(child_face_start):
                continue  # nothing merges at this width
            child_start = np.searchsorted(child_face_start, face_start)
            child_count = np.diff(np.append(child_start, len(child_face_start)))
            normal_sum = np.add.reduceat(normal, face_start)
            if not levels or len(code) <= _EXACT_BOX_FACES * len(face_start):
                face_count = np.diff(np.append(face_start, len(code)))
                table = _box_table(corners, face_start, face_count, normal_sum)
            else:
                table = _box_table(levels[-1].box_corners(), child_start, child_count, normal_sum)
            levels.append(_Level(table, child_start, child_count))
            child_face_start = face_start
            if len(face_start) == 1:
                break
        return levels

    # Queries -------------------------------------------------------------------
    def nearest_vertices(self, points):
        """Distance to, and index of, the nearest vertex (used by a face) for every point.

        Returns
        -------
        distance : (n,) float ndarray
        index : (n,) int ndarray
            Indices into the mesh's ``vertices``.
        """
        points = np.asarray(points, dtype=np.float64)
        order = _morton_order(points)
        distance, local = np.empty(len(points)), np.empty(len(points), dtype=np.int64)
        distance[order], local[order] = self._vertex_tree.query(points[order], workers=-1)
        return distance, self._used_vertices[local]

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
        missed, so the distance can be too large; :meth:`exact` starts from this result.

        Parameters
        ----------
        points : (n, 3) float ndarray

        Returns
        -------
        ClosestPoints
        """
        points = np.asarray(points, dtype=np.float64)
        order = _morton_order(points)
        best = self._paper(points[order])
        return self._result(best).take(np.argsort(order))

    def exact(self, points, start: ClosestPoints | None = None) -> ClosestPoints:
        """The true closest point over all triangles, for every point (certified search).

        Parameters
        ----------
        points : (n, 3) float ndarray
        start : ClosestPoints, optional
            Closest points already found for ``points`` on this mesh (e.g. by
            :meth:`paper`); their distances bound the search. Computed with :meth:`paper`
            when omitted.

        Returns
        -------
        ClosestPoints

        Notes
        -----
        Why no closer triangle is missed. Every group G of the hierarchy (a triangle, or a
        voxel's worth of them) lies in a ball of radius ``r_G`` around its centre ``c_G``, so
        every triangle of G is at least ``|p - c_G| - r_G`` from a point p. The search starts
        at one level, whose groups are split into bands by radius. Within a band of largest
        radius R, a point whose best distance so far is u queries its k nearest group
        centres. If the k-th of them is at least ``u + R`` away, every group of the band
        outside those k is at least u away and holds nothing closer: the point is certified
        for that band. Otherwise it is queried again with 4k neighbours, until certified or
        k covers the whole band. The best distance only decreases during the search, so a
        certificate issued with an earlier, larger u still holds.
        Each candidate group is opened (its children examined, down to the triangles) only
        if its oriented bounding box may hold a point closer than u, and a triangle is
        evaluated exactly only if the disk in its plane around its centroid, of its
        bounding-ball radius, may. Box and disk hold what they bound, so their distances are
        lower bounds. Every comparison carries a relative slack of 1e-9 towards keeping
        candidates, so rounding cannot discard a closer triangle.
        """
        points = np.asarray(points, dtype=np.float64)
        order = _morton_order(points)
        points = points[order]
        if start is None:
            best = self._paper(points)
        else:
            best = _Best.starting_from(start.take(order), np.argsort(self._face_id))
        level = self._search_level(best.distance)
        bands = self._level_bands(level)

        def certify(rows):
            for band in bands:
                self._certify_band(points, rows, level, band, best)

        _in_threads(len(points), certify, self.threads)
        return self._result(best).take(np.argsort(order))

    # Internals (points in Morton order, faces in curve order) ------------------
    def _paper(self, points) -> _Best:
        _, local = self._vertex_tree.query(points, workers=-1)
        best = _Best.none_yet(self._used_vertices[local])
        nearest = best.nearest_vertex
        count = self._vertex_count[nearest]

        for lo, hi in _batches(count, PAIR_BUDGET):
            position, owner = _expand(self._vertex_start[nearest[lo:hi]], count[lo:hi])
            self._offer_faces(points, lo + owner, self._vertex_faces[position], best)
        return best

    def _search_level(self, distance):
        """The lowest level whose typical group radius reaches the typical distance.

        Below it the k-nearest certificate needs many neighbours (about u / r of them);
        above it more groups are opened on the way down.
        """
        typical = float(np.median(distance)) if len(distance) else 0.0
        for level, groups in enumerate(self._levels):
            if np.median(groups.radius) >= typical:
                return level
        return len(self._levels) - 1

    def _level_bands(self, level):
        if level not in self._bands:
            self._bands[level] = _radius_bands(self._levels[level])
        return self._bands[level]

    def _certify_band(self, points, rows, level, band: _RadiusBand, best: _Best):
        """Certify (and improve) the best closest points of ``rows`` against one band."""
        size = len(band.members)
        pending = rows
        k_done, k = 0, min(_FIRST_K, size)
        while pending.size:
            uncertified = []
            per_chunk = max(1, PAIR_BUDGET // (k - k_done))
            for lo in range(0, len(pending), per_chunk):
                chunk = pending[lo:lo + per_chunk]
                p = points[chunk]
                # Neighbours 1..k_done were examined in the previous round.
                center_distance, local = band.tree.query(p, k=list(range(k_done + 1, k + 1)))
                groups = band.members[local]
                lower, scale = self._levels[level].lower_bound(p.T[:, :, None], groups)
                pair_row, pair_col = np.nonzero(_may_beat(lower, best.distance_of(chunk)[:, None], scale))
                self._open(points, chunk[pair_row], groups[pair_row, pair_col], level, best)
                if k < size:
                    reach = (best.distance_of(chunk) + band.max_radius) * (1 + _BOUND_SLACK)
                    uncertified.append(chunk[center_distance[:, -1] < reach])
            pending = np.concatenate(uncertified) if uncertified else pending[:0]
            k_done, k = k, min(4 * k, size)

    def _open(self, points, point_ids, groups, level, best):
        """Examine the children of candidate groups (grouped by point), down to the triangles."""
        parent = self._levels[level]
        count = parent.child_count[groups]
        for lo, hi in _batches(count, PAIR_BUDGET):
            children, owner = _expand(parent.child_start[groups[lo:hi]], count[lo:hi])
            pair_point = point_ids[lo:hi][owner]
            p = points[pair_point].T
            if level == 0:
                lower, scale = _disk_lower_bound(self._face_disks, p, children)
            else:
                lower, scale = self._levels[level - 1].lower_bound(p, children)
            kept = np.flatnonzero(_may_beat(lower, best.distance_of(pair_point), scale))
            if level == 0:
                self._offer_faces(points, pair_point[kept], children[kept], best)
            else:
                self._open(points, pair_point[kept], children[kept], level - 1, best)

    def _offer_faces(self, points, point_ids, face, best: _Best):
        """Exact distances for (point, face) pairs grouped by point; keep the best per point."""
        p = np.ascontiguousarray(points[point_ids].T)
        tri = self._triangles.take(face)
        v, w = _barycentric_of_closest(p, tri)
        offset = tri.point(v, w) - p
        best.offer(point_ids, _dot(offset, offset), face, v, w)

    def _result(self, best: _Best) -> ClosestPoints:
        tri = self._triangles.take(best.face)
        return ClosestPoints(
            distance=best.distance,
            point=tri.point(best.v, best.w).T,
            face=self._face_id[best.face],
            barycentric=np.column_stack([1.0 - best.v - best.w, best.v, best.w]),
            nearest_vertex=best.nearest_vertex,
        )


def _in_threads(n, work, threads):
    """Run ``work(rows)`` on ``threads`` contiguous blocks of ``range(n)``, in parallel threads.

    Blocks touch disjoint rows of the shared results, and numpy releases the GIL inside
    its array loops, so the blocks run in parallel.
    """
    blocks = [rows for rows in np.array_split(np.arange(n), threads) if rows.size]
    if len(blocks) <= 1:
        for rows in blocks:
            work(rows)
        return
    with ThreadPoolExecutor(max_workers=len(blocks)) as pool:
        for future in [pool.submit(work, rows) for rows in blocks]:
            future.result()


def _disk_lower_bound(disks, p, face):
    """Distance from (3, n) points to the disk holding each paired triangle, and its scale.

    ``disks`` rows: centroid (3), unit normal (3), radius (1). The disk lies in the
    triangle's plane, centred on its centroid, with the distance to its farthest corner as
    radius, so it holds the triangle.
    """
    d = disks[:, face]
    offset = p - d[0:3]
    height = _dot(offset, d[3:6])
    offset *= offset
    lateral = offset[0] + offset[1] + offset[2]
    lateral -= height * height
    np.maximum(lateral, 0.0, out=lateral)
    np.sqrt(lateral, out=lateral)
    lateral -= d[6]
    np.maximum(lateral, 0.0, out=lateral)
    return np.hypot(height, lateral, out=lateral), d[6]


def _corners(vertices, faces):
    """Corners a, b, c ((m, 3) each), centroids and bounding-ball radii (about the centroid) of faces."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    centroid = (a + b + c) / 3.0
    radius = np.sqrt(np.max([np.sum((x - centroid) ** 2, axis=1) for x in (a, b, c)], axis=0))
    return a, b, c, centroid, radius


def _box_table(corners, run_start, run_count, normal_sum):
    """The :class:`_Level` table of oriented boxes holding the convex hull of each run of items.

    ``corners`` are the items' corner arrays ((items, 3) each: triangle corners, or the
    corners of boxes), items in curve order, runs contiguous. Each box is aligned with the
    run's summed normal; its other two axes are fixed by that normal alone (any
    orthonormal axes give a valid box, these give a thin one on a smooth surface). Works
    corner by corner and axis by axis to keep the temporaries at one (m,) or (m, 3) array.
    """
    axis = _unit_rows(normal_sum)
    axis[~axis.any(axis=1)] = (0.0, 0.0, 1.0)
    # Second axis: normal x (the world axis least aligned with it), then the third.
    least = np.eye(3)[np.argmin(np.abs(axis), axis=1)]
    second = _unit_rows(np.cross(axis, least))
    frame = np.stack([axis, second, np.cross(axis, second)], axis=1)  # (K, 3 axes, 3)
    owner = np.repeat(np.arange(len(run_start)), run_count)
    reference = np.min([np.minimum.reduceat(x, run_start) for x in corners], axis=0)
    low = np.full((len(run_start), 3), np.inf)
    high = np.full((len(run_start), 3), -np.inf)
    for j in range(3):
        direction = frame[:, j][owner]
        for x in corners:
            along = np.einsum("ij,ij->i", x - reference[owner], direction)
            np.minimum(low[:, j], np.minimum.reduceat(along, run_start), out=low[:, j])
            np.maximum(high[:, j], np.maximum.reduceat(along, run_start), out=high[:, j])
    center = reference + np.einsum("nij,ni->nj", frame, 0.5 * (low + high))
    radius = np.max([np.maximum.reduceat(np.sqrt(np.sum((x - center[owner]) ** 2, axis=1)), run_start)
                     for x in corners], axis=0)
    table = np.vstack([center.T, frame.reshape(-1, 9).T, 0.5 * (high - low).T, radius])
    return np.ascontiguousarray(table)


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


def _morton_order(points):
    """Permutation putting points in Z-curve order (neighbours in space become neighbours in memory)."""
    extent = float(np.ptp(points, axis=0).max()) if len(points) else 0.0
    if not extent > 0:
        return np.arange(len(points))
    low = points.min(axis=0)
    scale = (2.0 ** _MORTON_BITS - 1) / extent
    return np.argsort(_morton_code(((points - low) * scale).astype(np.uint64)), kind="stable")


def _unit_rows(vectors):
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)
