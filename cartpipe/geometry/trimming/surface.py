"""One surface during correspondence trimming: the faces left, and exact facts about the other surface.

Removing faces only updates use counts of edges and vertices, so the border of what is
left is always one vectorized pass away, without rebuilding a mesh. After a removal,
only the vertices whose closest face on the other surface went are searched again
(:func:`refresh`), and only on the few faces of the other surface that can hold their
new closest point (:func:`closest_on`): every other fact stays exact.
"""

from __future__ import annotations

import itertools

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_normals
from cartpipe.geometry.closest_point import BOUNDARY_TOLERANCE, TriangleMeshIndex, closest_points_on_mesh
from cartpipe.geometry.normals import averaging_operator, face_normals_at_scale
from cartpipe.geometry.topology import edge_table as build_edge_table
from cartpipe.geometry.trimming.corners import any_corner
from cartpipe.geometry.trimming.result import KEPT, Correspondence

# Nearest vertices tried for an alive one before searching the alive vertices only.
_NEAREST_TRIES = 16
# ... and at most this many for the few points that found none alive among them.
_NEAREST_TRIES_MOST = 8192
# Faces whose longest edge exceeds this many times the median are searched apart.
LONG_FACE_FACTOR = 2.0


class TrimmedSurface:
    """One of the two surfaces while trimming: which faces are left, and facts about the other surface.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    correspondence : Correspondence
        Facts about the other (untrimmed) surface for every vertex; copied.
    normal_radius : float
        Scale (mm) of the normals the wall criterion locates walls with (0: each face's own).
    edge_table : (edge_of, edges), optional
        :func:`cartpipe.geometry.topology.edge_table` of ``faces``, when the caller has it
        (``Mesh.edge_table``).
    face_normal_vectors : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces``, when the caller has
        them (``Mesh.face_normal_vectors``).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> facts = Correspondence(np.ones(4), np.zeros(4, int), v)
    >>> side = TrimmedSurface(v, np.array([[0, 1, 2], [1, 3, 2]]), facts, 0.0)
    >>> side.remove(np.array([False, True]), 1), side.vertex_alive.tolist()
    (1, [True, True, True, False])
    """

    @classmethod
    def facing(cls, vertices, faces, other_vertices, other_faces, normal_radius=0.0) -> "TrimmedSurface":
        """A surface with its correspondence measured on the other surface (exact closest points).

        The pipeline measures the correspondence with the ``distance`` kernel; this is the same
        measurement for arrays, for examples and tests.

        Examples
        --------
        >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
        >>> side = TrimmedSurface.facing(v + [0, 0, 2.0], np.array([[0, 1, 2]]), v, np.array([[0, 1, 2]]))
        >>> side.facts.distance.tolist()
        [2.0, 2.0, 2.0]
        """
        found = closest_points_on_mesh(vertices, other_vertices, other_faces)
        facts = Correspondence(found.distance, found.face, found.point)
        return cls(vertices, faces, facts, normal_radius=normal_radius)

    def __init__(self, vertices, faces, correspondence: Correspondence, normal_radius: float, edge_table=None,
                 face_normal_vectors=None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.facts = correspondence.copy()
        n_vertices, n_faces = len(self.vertices), len(self.faces)
        self.edge_of, self.edges = edge_table if edge_table is not None else build_edge_table(self.faces, n_vertices)
        self.face_edges = self.edge_of.reshape(3, n_faces).T
        self.edge_use = np.bincount(self.edge_of, minlength=len(self.edges))
        self.vertex_use = np.bincount(self.faces.ravel(), minlength=n_vertices)
        self.face_alive = np.ones(n_faces, dtype=bool)
        self.removed_by = np.full(n_faces, KEPT, dtype=np.int8)
        # Criterion (c) finds walls with the normals at scale, then follows a wall found so
        # to its foot with the faces' own normals (see cartpipe.geometry.trimming.wall).
        self.normal_radius = normal_radius
        cross = triangle_normals(self.vertices, self.faces) if face_normal_vectors is None else face_normal_vectors
        self.face_areas = normal_lengths(cross) / 2.0
        self.own_normals = _unit(cross)
        self._face_normals = None
        self._vertex_faces = None
        self._counterpart_cos = {}
        self._changed = {True: [], False: []}
        self._long_faces = None
        self._vertex_tree = None
        self._border = None

    @property
    def face_normals(self):
        """Face normals at ``normal_radius``: computed on first use, which criterion (c) makes only
        when some face is steep by its own normal (a diffusion over the whole mesh, ~0.3 s at 300k)."""
        if self._face_normals is None:
            # The averaging operator from the edge table this surface already holds (no second sort).
            self._face_normals = (face_normals_at_scale(self.vertices, self.faces, self.normal_radius,
                                                        operator=averaging_operator(self.vertices, self.faces,
                                                                                    self.edges))
                                  if self.normal_radius > 0 else self.own_normals)
        return self._face_normals

    def faces_around(self, vertices):
        """All faces (alive or not) with a corner in ``vertices`` (repeats possible), by vertex, then face."""
        import scipy.sparse as sp

        if self._vertex_faces is None:
            # The vertex-face incidence in CSR form: scipy's COO -> CSR conversion is a
            # counting sort that keeps the faces of each vertex in increasing order.
            n_faces = len(self.faces)
            incidence = sp.csr_matrix((np.ones(3 * n_faces, dtype=np.int8),
                                       (self.faces.ravel(), np.repeat(np.arange(n_faces), 3))),
                                      shape=(len(self.vertices), n_faces))
            self._vertex_faces = incidence.indices, incidence.indptr.astype(np.int64)
        faces, start = self._vertex_faces
        count = start[vertices + 1] - start[vertices]
        first = np.repeat(start[vertices] - np.cumsum(count) + count, count)
        return faces[first + np.arange(count.sum())]

    def counterpart_cos(self, other, at_scale=True):
        """(m, 3) |cos| of the angle between each face and the other surface's face at each corner's closest point.

        With the normals at scale (``at_scale``) or each face's own. Kept up to date for
        the faces around vertices whose facts were recomputed since.
        """
        own, counterpart = (self.face_normals, other.face_normals) if at_scale else (self.own_normals, other.own_normals)
        if at_scale not in self._counterpart_cos:
            self._changed[at_scale] = []
            # Corner by corner: the same products as one (m, 3, 3) gather, which held ~86 MB at 1.2M faces.
            cos = np.empty(self.faces.shape)
            for corner in range(3):
                cos[:, corner] = np.einsum("ij,ij->i", own, counterpart[self.facts.closest_face[self.faces[:, corner]]])
            self._counterpart_cos[at_scale] = np.abs(cos, out=cos)
        elif self._changed[at_scale]:
            faces = np.unique(self.faces_around(np.concatenate(self._changed[at_scale])))
            self._changed[at_scale] = []
            counterpart = counterpart[self.facts.closest_face[self.faces[faces]]]
            self._counterpart_cos[at_scale][faces] = np.abs(np.einsum("ij,ikj->ik", own[faces], counterpart))
        return self._counterpart_cos[at_scale]

    @property
    def vertex_alive(self):
        """(n,) bool: vertices used by a face still alive."""
        return self.vertex_use > 0

    @property
    def n_faces_alive(self):
        return int(np.count_nonzero(self.face_alive))

    def boundary_vertex_mask(self):
        """(n,) bool: vertices on the border of what is left."""
        if self._border is None:
            self._border = np.zeros(len(self.vertices), dtype=bool)
            self._border[self.edges[self.edge_use == 1].ravel()] = True
        return self._border

    def remove(self, mask, reason):
        """Remove the faces in ``mask`` (alive ones only) for ``reason``; returns how many."""
        mask = mask & self.face_alive
        count = int(np.count_nonzero(mask))
        if count:
            self.removed_by[mask] = reason
            self.face_alive &= ~mask
            self.edge_use -= np.bincount(self.face_edges[mask].ravel(), minlength=len(self.edges))
            self.vertex_use -= np.bincount(self.faces[mask].ravel(), minlength=len(self.vertices))
            self._border = None
        return count

    def faces_possibly_within(self, points, reach):
        """Alive faces that may come within ``reach[i]`` of ``points[i]`` for some i (a superset).

        Every point of a triangle is within its longest edge of each corner, so a face is
        a candidate when a corner is within ``reach`` plus that edge of a point. The few
        faces much longer than the rest (a tissue wall sampled by a few rows of slivers)
        are searched apart, by their own length, so that they do not widen the search
        around every point.
        """
        from scipy.spatial import cKDTree

        if self._long_faces is None:
            span = self.vertices[self.edges[:, 0]] - self.vertices[self.edges[:, 1]]
            edge_length = np.sqrt(np.einsum("ij,ij->i", span, span))[self.face_edges]
            longest = np.maximum(np.maximum(edge_length[:, 0], edge_length[:, 1]), edge_length[:, 2])
            limit = LONG_FACE_FACTOR * float(np.median(longest))
            self._long_faces = np.flatnonzero(longest > limit)
            self._regular_edge = float(longest[longest <= limit].max(initial=0.0))
            self._long_edge = float(longest[self._long_faces].max(initial=0.0))
            self._long_face_tree = cKDTree(self.vertices[self.faces[self._long_faces, 0]])
        near = np.zeros(len(self.vertices), dtype=bool)
        near[_within(self._all_vertex_tree(), points, reach + self._regular_edge)] = True
        candidate = np.zeros(len(self.faces), dtype=bool)
        candidate[self.faces_around(np.flatnonzero(near))] = True
        if len(self._long_faces):
            candidate[self._long_faces] = False
            candidate[self._long_faces[_within(self._long_face_tree, points, reach + self._long_edge)]] = True
        return np.flatnonzero(self.face_alive & candidate)

    def _all_vertex_tree(self):
        from scipy.spatial import cKDTree

        if self._vertex_tree is None:
            self._vertex_tree = cKDTree(self.vertices, balanced_tree=False)
        return self._vertex_tree

    def nearest_alive(self, points):
        """Distance to, and index of, the nearest vertex still used by an alive face, for each point."""
        from scipy.spatial import cKDTree

        k = min(_NEAREST_TRIES, len(self.vertices))
        distance, index = self._all_vertex_tree().query(points, k=k)
        distance, index = distance.reshape(len(points), k), index.reshape(len(points), k)
        alive = self.vertex_alive[index]
        found = alive.any(axis=1)
        first = np.argmax(alive, axis=1)
        rows = np.arange(len(points))
        bound, nearest = distance[rows, first], index[rows, first]
        k_more = k
        while not found.all() and k_more < min(_NEAREST_TRIES_MOST, len(self.vertices)):
            # Deep inside a removed region: more of the nearest vertices first (a few points
            # among many; a tree of the alive vertices costs ~0.2 s at 600k vertices).
            k_more = min(k_more * 8, _NEAREST_TRIES_MOST, len(self.vertices))
            lost = np.flatnonzero(~found)
            distance, index = self._all_vertex_tree().query(points[lost], k=k_more)
            distance, index = distance.reshape(len(lost), k_more), index.reshape(len(lost), k_more)
            alive = self.vertex_alive[index]
            now = alive.any(axis=1)
            first = np.argmax(alive, axis=1)
            rows = np.arange(len(lost))
            bound[lost[now]], nearest[lost[now]] = distance[rows, first][now], index[rows, first][now]
            found[lost[now]] = True
        if not found.all():
            # Farther still: search the alive vertices themselves.
            alive_vertices = np.flatnonzero(self.vertex_alive)
            bound[~found], local = cKDTree(self.vertices[alive_vertices]).query(points[~found])
            nearest[~found] = alive_vertices[local]
        return bound, nearest


def _unit(normal):
    """Rows of ``normal`` scaled to unit length (zero rows stay zero)."""
    length = np.linalg.norm(normal, axis=-1, keepdims=True)
    return np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)


def _within(tree, points, radius):
    """Indices of the tree's points within ``radius[i]`` of some ``points[i]`` (possibly more)."""
    # Query points come in dense clusters (along a border just trimmed) whose balls
    # overlap: the balls of the points in one cubic cell lie in the ball around the
    # cell's centre of their largest radius plus half its diagonal, and far fewer cells
    # than points need listing.
    side = max(float(np.median(radius)), np.finfo(float).tiny)
    cell, group = _unique_cells(np.floor(points / side).astype(np.int64))
    widest = np.zeros(len(cell))
    np.maximum.at(widest, group, radius)
    balls = tree.query_ball_point((cell + 0.5) * side, widest + side * np.sqrt(3.0) / 2.0, return_sorted=False)
    return np.fromiter(itertools.chain.from_iterable(balls), dtype=np.int64)


def _unique_cells(cells):
    """``np.unique(cells, axis=0, return_inverse=True)`` for (k, 3) integer cells, by one integer key per row."""
    low = cells.min(axis=0) if len(cells) else np.zeros(3, dtype=np.int64)
    span = (cells.max(axis=0) if len(cells) else low) - low + 1
    if len(cells) == 0 or float(span[0]) * float(span[1]) * float(span[2]) >= 2.0 ** 62:
        unique, group = np.unique(cells, axis=0, return_inverse=True)
        return unique, group.ravel()
    # Row-major keys order the cells as unique(axis=0) does (lexicographically).
    shifted = cells - low
    keys, group = np.unique((shifted[:, 0] * span[1] + shifted[:, 1]) * span[2] + shifted[:, 2], return_inverse=True)
    unique = np.stack([keys // (span[1] * span[2]), keys // span[2] % span[1], keys % span[2]], axis=1) + low
    return unique, group.ravel()


def closest_on(other: TrimmedSurface, points, bound=None):
    """Exact closest points on what is left of ``other``, searched on a small patch.

    The nearest alive vertex (or ``bound``) bounds the distance; only alive faces that can
    come that close are indexed, so the search is exact without indexing the whole surface.

    Parameters
    ----------
    other : TrimmedSurface
    points : (k, 3) float ndarray
    bound : (k,) float ndarray, optional
        Distance from each point to some point of an alive face of ``other``, when the
        caller knows one (a neighbour's closest point): it saves the nearest-vertex search.
        Any bound gives the same result, as every face as close as the closest point (all
        the tied faces) is searched.

    Returns
    -------
    found : ClosestPoints
        On the patch (``found.face`` indexes the patch).
    face : (k,) int ndarray
        Face of ``other`` holding each closest point.
    """
    if bound is None:
        bound, _ = other.nearest_alive(points)
    candidates = other.faces_possibly_within(points, bound)
    used, local = np.unique(other.faces[candidates], return_inverse=True)
    found = TriangleMeshIndex(other.vertices[used], local.reshape(-1, 3)).exact(points)
    return found, candidates[found.face]


def refresh(side: TrimmedSurface, other: TrimmedSurface) -> np.ndarray:
    """Recompute the facts of ``side``'s vertices whose closest face was removed.

    Every other fact is still exact: the closest point over all of the other surface is
    also the closest over what is left of it, as long as its face is left.

    Returns
    -------
    (k,) int ndarray
        The indices of the recomputed vertices.

    Examples
    --------
    With the other surface's faces over x < 1 gone, the vertices above them (and those
    above their border at x = 1, whose tied closest face was one of them) are searched
    again, and find the new border 1 mm away sideways:

    >>> from scipy.spatial import Delaunay
    >>> xy = np.stack(np.meshgrid(np.arange(9) * 0.5, np.arange(9) * 0.5), -1).reshape(-1, 2)
    >>> faces = Delaunay(xy).simplices
    >>> def facing(vertices, other):
    ...     return TrimmedSurface.facing(vertices, faces, other, faces)
    >>> bone = np.c_[xy, np.zeros(len(xy))]
    >>> layer, under = facing(np.c_[xy, np.full(len(xy), 1.0)], bone), facing(bone, np.c_[xy, np.ones(len(xy))])
    >>> under.remove(bone[faces].mean(axis=1)[:, 0] < 1.0, 1) > 0
    True
    >>> stale = refresh(layer, under)
    >>> float(layer.facts.distance[0]), bool(xy[stale, 0].max() <= 1.0)
    (1.4142135623730951, True)
    """
    facts = side.facts
    stale = np.flatnonzero(side.vertex_alive & ~other.face_alive[facts.closest_face])
    if len(stale) == 0:
        return stale
    found, face = closest_on(other, side.vertices[stale])
    facts.distance[stale] = found.distance
    facts.closest_point[stale] = found.point
    facts.closest_face[stale] = face
    for changed in side._changed.values():
        changed.append(stale)
    return stale


def on_border(other: TrimmedSurface, point, face) -> np.ndarray:
    """Whether points lying on faces ``face`` of ``other`` lie on its (current) border.

    The rule of :func:`cartpipe.geometry.closest_point.closest_on_boundary` (on a border
    edge of its face, or at a border vertex, by barycentric weights), with the border
    read from the live edge use counts instead of recomputed from the faces.
    """
    result = np.zeros(len(face), dtype=bool)
    # Only faces with a corner on the border can hold a border point.
    touching = np.flatnonzero(any_corner(other.boundary_vertex_mask()[other.faces[face]]))
    point, face = point[touching], face[touching]
    corners = other.vertices[other.faces[face]]
    ab, ac = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    ap = point - corners[:, 0]
    ab_ab, ab_ac, ac_ac = (np.einsum("ij,ij->i", x, y) for x, y in ((ab, ab), (ab, ac), (ac, ac)))
    ab_ap, ac_ap = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    gram = ab_ab * ac_ac - ab_ac ** 2
    inverse = np.divide(1.0, gram, out=np.zeros_like(gram), where=gram > 0)
    v = (ac_ac * ab_ap - ab_ac * ac_ap) * inverse
    w = (ab_ab * ac_ap - ab_ac * ab_ap) * inverse
    on_edge_of = np.abs(np.c_[1.0 - v - w, v, w]) <= BOUNDARY_TOLERANCE
    # Corner i's weight vanishes on the edge opposite it, which leaves corner i + 1.
    border_edge = (other.edge_use == 1)[other.face_edges[face]]
    opposite_border = border_edge[:, [1, 2, 0]]
    at_corner = on_edge_of.sum(axis=1) == 2
    corner = np.argmin(on_edge_of, axis=1)
    border_vertex = other.boundary_vertex_mask()[other.faces[face, corner]]
    result[touching] = np.where(at_corner, border_vertex, any_corner(on_edge_of & opposite_border))
    return result
