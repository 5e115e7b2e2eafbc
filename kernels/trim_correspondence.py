"""``trim_correspondence``: remove the parts of two facing surfaces that do not correspond.

Grabner et al. (2007), Section 3.5 and Fig. 6: (a) where one surface extends past
the other's border, and (b) where tissue left at the border makes the layer look
thicker than a maximum thickness ``d0``; and (c), the part of such tissue below ``d0``:
a flap standing steeply on the other surface at the border.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import bmat, coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.normals import face_normals_at_scale
from cartpipe.geometry.boundary import unpinched_faces
from cartpipe.geometry.topology import edge_table
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.closest_point import BOUNDARY_TOLERANCE, closest_points_on_mesh

CORRESPONDENCE_FIELDS = ("distance", "nearest_vertex", "closest_face", "closest_point")
# Nearest vertices tried for an alive one before searching the alive vertices only.
_NEAREST_TRIES = 16
# Faces whose longest edge exceeds this many times the median are searched apart.
LONG_FACE_FACTOR = 2.0
# Criterion (c): a layer's surface tilted by more than this from the other one thickens
# (or thins) by more than 1 mm per mm; the tissue flaps of Fig. 6b stand at ~80-90 degrees.
WALL_ANGLE_DEG = 45.0
# Criterion (c) locates walls with normals averaged over this radius (mm), so that scanner
# noise (0.03 mm at 0.1-0.3 mm spacing tilts one-ring normals by up to ~50 degrees) finds none.
NORMAL_RADIUS_MM = 1.0
# Criterion (b) peels a border vertex beyond d0 only where the layer, seen back from the
# other surface, is thinner than this fraction of the vertex's distance: the surfaces
# there diverge by more than 45 degrees at the scale of the thickness (a tissue flap),
# while a genuine rim thicker than d0 looks as thick from both sides (cos 45 = 0.71).
RIM_TILT_COS = float(np.cos(np.radians(45.0)))
# Criteria (b) and (c) removing more than this share of a surface's footprint stop the run.
MAX_TRIMMED_PERCENT = 20.0


@dataclass
class Correspondence:
    """Per-vertex facts about the other surface, as written by the ``distance`` kernel.

    Attributes
    ----------
    distance : (n,) float ndarray
        Distance of each vertex to the other surface (mm).
    nearest_vertex : (n,) int ndarray
        Nearest vertex of the other surface (the paper's nearest neighbour).
    closest_face : (n,) int ndarray
        Face of the other surface holding the closest point.
    closest_point : (n, 3) float ndarray
        The closest point itself.
    """

    distance: np.ndarray
    nearest_vertex: np.ndarray
    closest_face: np.ndarray
    closest_point: np.ndarray

    def copy(self) -> "Correspondence":
        return Correspondence(*(np.array(x) for x in (self.distance, self.nearest_vertex,
                                                      self.closest_face, self.closest_point)))


# Why a face was removed, in TrimResult.removed_by.
KEPT, EXTENT, THICK, PINCH, WALL = 0, 1, 2, 3, 4
CRITERIA = {EXTENT: "extent", THICK: "d0", WALL: "wall", PINCH: "pinch"}
PAIRS = ((0, 1), (1, 0))


@dataclass
class TrimResult:
    """What :func:`trim_correspondence` keeps and removes, for surfaces 1 and 2.

    Attributes
    ----------
    footprint : tuple of two (m_i,) float ndarrays
        Per face: its area projected onto the other surface (area times the mean
        ``|cos|`` to the other surface's normals at its corners' closest points, as they
        were when it was removed or at the end), for the share of the joint a criterion
        took: a tall tissue wall covers little of it.
    removed_by : tuple of two (m_i,) int8 ndarrays
        Per face: ``KEPT``, or the criterion that removed it: ``EXTENT`` (a, hanging
        over the other border), ``THICK`` (b, border thicker than d0), ``WALL`` (c, a
        steep flap diverging from the other surface at the border) or ``PINCH``
        (hanging on by one border vertex at the end).
    correspondence : tuple of two Correspondence
        Facts about the other *trimmed* surface, for every vertex (indices still refer
        to the untrimmed other surface; meaningful on kept vertices).
    passes : int
        Passes of criteria (b) and (c) over both surfaces, the last one removing nothing.
    recomputed : tuple of two ints
        Vertices whose facts were recomputed because their nearest vertex or closest face was removed.
    closest_on_border : tuple of two (n_i,) bool ndarrays
        Whether each vertex's closest point lies on the border of the other trimmed surface.
    """

    removed_by: tuple
    footprint: tuple
    correspondence: tuple
    passes: int
    recomputed: tuple
    closest_on_border: tuple

    @property
    def keep(self) -> tuple:
        """Faces kept on each surface, (m_i,) bool ndarrays."""
        return tuple(r == KEPT for r in self.removed_by)

    def trimmed_share(self, criteria=(THICK, WALL)) -> tuple:
        """Percent of each surface's footprint (after criterion (a)) that ``criteria`` removed."""
        shares = []
        for removed_by, footprint in zip(self.removed_by, self.footprint):
            total = footprint[removed_by != EXTENT].sum()
            taken = footprint[np.isin(removed_by, criteria)].sum()
            shares.append(float(100.0 * taken / total) if total > 0 else 0.0)
        return tuple(shares)

    def removed(self, criterion) -> tuple:
        """Faces removed from each surface by ``criterion`` (``EXTENT``, ``THICK``, ``WALL`` or ``PINCH``)."""
        return tuple(int(np.count_nonzero(r == criterion)) for r in self.removed_by)


_VANISHED = {
    EXTENT: ("trimming removed all of {name}: its faces all hang over the border of the other "
             "surface, so the two surfaces do not overlap"),
    THICK: ("d0 = {d0:g} mm is too small for this specimen: shrinking {name} until its border "
            "is within d0 of the other surface removed all of it"),
    WALL: ("trimming removed all of {name}: it stands at more than {angle:g} degrees to the other "
           "surface, so the two surfaces do not face each other"),
}


class SurfacesVanished(ValueError):
    """Trimming removed every face of surface ``index`` (0 or 1) by ``criterion`` (EXTENT, THICK or WALL)."""

    def __init__(self, criterion, index, d0, angle):
        self.criterion, self.index, self.d0, self.angle = criterion, index, d0, angle
        super().__init__(self.message_for(f"surface {index + 1}"))

    def message_for(self, name):
        return _VANISHED[self.criterion].format(name=name, d0=self.d0, angle=self.angle)


class _TrimmedSurface:
    """One surface during trimming: which faces are left, and facts about the other surface.

    Face removal only updates use counts of edges and vertices, so the boundary of
    the current surface is always one vectorized pass away, without rebuilding the mesh.
    """

    def __init__(self, vertices, faces, correspondence: Correspondence, normal_radius=NORMAL_RADIUS_MM):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.facts = correspondence.copy()
        n_vertices, n_faces = len(self.vertices), len(self.faces)
        self.edge_of, self.edges = edge_table(self.faces, n_vertices)
        self.face_edges = self.edge_of.reshape(3, n_faces).T
        self.edge_use = np.bincount(self.edge_of, minlength=len(self.edges))
        self.vertex_use = np.bincount(self.faces.ravel(), minlength=n_vertices)
        self.face_alive = np.ones(n_faces, dtype=bool)
        self.removed_by = np.full(n_faces, KEPT, dtype=np.int8)
        # Criterion (c) finds walls with the normals at scale, then follows a wall found so
        # to its foot with the faces' own normals (see _wall_faces).
        self.normal_radius = normal_radius
        self.own_normals = _unit_normals(self.vertices, self.faces)
        self._face_normals = None
        # Faces around vertex v: _vertex_faces[_vertex_start[v]:][:_vertex_count[v]].
        self._vertex_faces = np.argsort(self.faces.ravel(), kind="stable") // 3
        self._vertex_count = self.vertex_use.copy()
        self._vertex_start = np.cumsum(self._vertex_count) - self._vertex_count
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
            self._face_normals = (face_normals_at_scale(self.vertices, self.faces, self.normal_radius)
                                  if self.normal_radius > 0 else self.own_normals)
        return self._face_normals

    def faces_around(self, vertices):
        """All faces (alive or not) with a corner in ``vertices`` (repeats possible)."""
        count = self._vertex_count[vertices]
        first = np.repeat(self._vertex_start[vertices] - np.cumsum(count) + count, count)
        return self._vertex_faces[first + np.arange(count.sum())]

    def counterpart_cos(self, other, at_scale=True):
        """(m, 3) |cos| of the angle between each face and the other surface's face at each corner's closest point.

        With the normals at scale (``at_scale``) or each face's own. Kept up to date for
        the faces around vertices whose facts were recomputed since.
        """
        if at_scale not in self._counterpart_cos:
            faces = np.arange(len(self.faces))
            self._counterpart_cos[at_scale] = np.empty((len(self.faces), 3))
            self._changed[at_scale] = []
        elif self._changed[at_scale]:
            faces = np.unique(self.faces_around(np.concatenate(self._changed[at_scale])))
        else:
            return self._counterpart_cos[at_scale]
        self._changed[at_scale] = []
        own, counterpart = (self.face_normals, other.face_normals) if at_scale else (self.own_normals, other.own_normals)
        counterpart = counterpart[self.facts.closest_face[self.faces[faces]]]
        self._counterpart_cos[at_scale][faces] = np.abs(np.einsum("ij,ikj->ik", own[faces], counterpart))
        return self._counterpart_cos[at_scale]

    @property
    def vertex_alive(self):
        return self.vertex_use > 0

    @property
    def n_faces_alive(self):
        return int(np.count_nonzero(self.face_alive))

    def boundary_vertex_mask(self):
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
        if self._long_faces is None:
            span = self.vertices[self.edges[:, 0]] - self.vertices[self.edges[:, 1]]
            longest = np.sqrt(np.einsum("ij,ij->i", span, span))[self.face_edges].max(axis=1)
            limit = LONG_FACE_FACTOR * float(np.median(longest))
            self._long_faces = np.flatnonzero(longest > limit)
            self._regular_edge = float(longest[longest <= limit].max(initial=0.0))
            self._long_edge = float(longest[self._long_faces].max(initial=0.0))
            self._long_face_tree = cKDTree(self.vertices[self.faces[self._long_faces, 0]])
        near = np.zeros(len(self.vertices), dtype=bool)
        near[_within(self._all_vertex_tree(), points, reach + self._regular_edge)] = True
        candidate = near[self.faces].any(axis=1)
        if len(self._long_faces):
            candidate[self._long_faces] = False
            candidate[self._long_faces[_within(self._long_face_tree, points, reach + self._long_edge)]] = True
        return np.flatnonzero(self.face_alive & candidate)

    def _all_vertex_tree(self):
        if self._vertex_tree is None:
            self._vertex_tree = cKDTree(self.vertices)
        return self._vertex_tree

    def nearest_alive_distance(self, points):
        """Distance from each point to the nearest vertex still used by an alive face."""
        k = min(_NEAREST_TRIES, len(self.vertices))
        distance, index = self._all_vertex_tree().query(points, k=k)
        distance, index = distance.reshape(len(points), k), index.reshape(len(points), k)
        alive = self.vertex_alive[index]
        found = alive.any(axis=1)
        bound = distance[np.arange(len(points)), np.argmax(alive, axis=1)]
        if not found.all():
            # Deep inside a removed region: search the alive vertices themselves.
            alive_tree = cKDTree(self.vertices[self.vertex_alive])
            bound[~found] = alive_tree.query(points[~found])[0]
        return bound


def _within(tree, points, radius):
    """Indices of the tree's points within ``radius[i]`` of some ``points[i]`` (possibly more)."""
    # Query points come in dense clusters (along a border just trimmed) whose balls
    # overlap: the balls of the points in one cubic cell lie in the ball around the
    # cell's centre of their largest radius plus half its diagonal, and far fewer cells
    # than points need listing.
    side = max(float(np.median(radius)), np.finfo(float).tiny)
    cell, group = np.unique(np.floor(points / side).astype(np.int64), axis=0, return_inverse=True)
    widest = np.zeros(len(cell))
    np.maximum.at(widest, group.ravel(), radius)
    balls = tree.query_ball_point((cell + 0.5) * side, widest + side * np.sqrt(3.0) / 2.0, return_sorted=False)
    return np.concatenate([np.asarray(ball, dtype=np.int64) for ball in balls])


def _closest_on(other: _TrimmedSurface, points):
    """Exact closest points on what is left of ``other``, searched on a small patch.

    The nearest alive vertex bounds the distance; only alive faces that can come that
    close are indexed, so the search is exact without indexing the whole surface.
    Returns the closest points, and the face and nearest vertex of ``other`` of each.
    """
    bound = other.nearest_alive_distance(points)
    candidates = other.faces_possibly_within(points, bound)
    used, local = np.unique(other.faces[candidates], return_inverse=True)
    found = closest_points_on_mesh(points, other.vertices[used], local.reshape(-1, 3), method="exact")
    return found, candidates[found.face], used[found.nearest_vertex]


def _refresh(side: _TrimmedSurface, other: _TrimmedSurface) -> np.ndarray:
    """Recompute the facts of ``side``'s vertices whose nearest vertex or closest face was removed.

    Every other fact is still exact: the nearest vertex (closest point) over all of
    the other surface is also the nearest over what is left of it, as long as it is left.
    Returns the indices of the recomputed vertices.
    """
    facts = side.facts
    stale = side.vertex_alive & ~(other.vertex_alive[facts.nearest_vertex]
                                  & other.face_alive[facts.closest_face])
    stale = np.flatnonzero(stale)
    if len(stale) == 0:
        return stale
    found, face, nearest = _closest_on(other, side.vertices[stale])
    facts.distance[stale] = found.distance
    facts.closest_point[stale] = found.point
    facts.closest_face[stale] = face
    facts.nearest_vertex[stale] = nearest
    for changed in side._changed.values():
        changed.append(stale)
    return stale


def _on_border(other: _TrimmedSurface, point, face) -> np.ndarray:
    """Whether points lying on faces ``face`` of ``other`` lie on its (current) border.

    The rule of :func:`cartpipe.kernels.distance.closest_on_boundary` (on a border edge of its
    face, or at a border vertex, by barycentric weights), with the border read from the
    live edge use counts instead of recomputed from the faces.
    """
    result = np.zeros(len(face), dtype=bool)
    # Only faces with a corner on the border can hold a border point.
    touching = np.flatnonzero(other.boundary_vertex_mask()[other.faces[face]].any(axis=1))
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
    result[touching] = np.where(at_corner, border_vertex, np.any(on_edge_of & opposite_border, axis=1))
    return result


def _extent_faces(side: _TrimmedSurface, other: _TrimmedSurface, candidates=None):
    """Criterion (a): faces hanging over the other surface's border (among ``candidates``, if given).

    The paper's test: all three vertices have their nearest neighbour on the other
    surface's border. Near that border it also holds for faces straddling it, up to
    about half an edge inside, which would pull the trimmed border inwards (and take
    the corner triangles of two matching borders); so a face passing it is removed only
    if its centroid, too, has its closest point on the border: it lies beyond it.
    """
    on_border = other.boundary_vertex_mask()
    considered = side.face_alive if candidates is None else side.face_alive & candidates
    hanging = np.flatnonzero(considered & on_border[side.facts.nearest_vertex[side.faces]].all(axis=1))
    mask = np.zeros(len(side.faces), dtype=bool)
    if len(hanging) == 0:
        return mask
    # Faces whose three vertices lie beyond the border by more than the face's longest
    # edge are beyond it whole; only those nearer the border need their centroid projected.
    corners = side.faces[hanging]
    facts = side.facts
    offset = side.vertices[corners] - facts.closest_point[corners]
    normal = _unit_normals(other.vertices, other.faces[facts.closest_face[corners]])
    lateral = np.linalg.norm(offset - np.sum(offset * normal, axis=2, keepdims=True) * normal, axis=2)
    size = np.linalg.norm(side.vertices[corners] - side.vertices[np.roll(corners, 1, axis=1)], axis=2).max(axis=1)
    on_border = _on_border(other, facts.closest_point[corners.ravel()], facts.closest_face[corners.ravel()])
    clear = (on_border.reshape(-1, 3) & (lateral > size[:, None])).all(axis=1)
    mask[hanging[clear]] = True
    near = hanging[~clear]
    if len(near):
        found, face, _ = _closest_on(other, side.vertices[side.faces[near]].mean(axis=1))
        mask[near] = _on_border(other, found.point, face)
    return _reaching_border(side, mask)


def _unit_normals(vertices, faces):
    """Unit normals of faces given as an (..., 3) index array (zero for degenerate faces)."""
    a, b, c = (vertices[faces[..., i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=-1, keepdims=True)
    return np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)


def _pieces(side: _TrimmedSurface, mask):
    """The faces of ``mask``, their vertices, and the piece (vertex-connected within ``mask``) of each."""
    chosen = np.flatnonzero(mask)
    corners = side.faces[chosen]
    vertices, local = np.unique(corners, return_inverse=True)
    incidence = coo_matrix((np.ones(corners.size, dtype=np.int8),
                            (np.repeat(np.arange(len(chosen)), 3), local.ravel())),
                           shape=(len(chosen), len(vertices)))
    _, label = connected_components(bmat([[None, incidence], [incidence.T, None]]), directed=False)
    return chosen, vertices, label[:len(chosen)], label[len(chosen):]


def _reaching_border(side: _TrimmedSurface, mask):
    """The faces of ``mask`` in pieces (vertex-connected within ``mask``) that touch the border.

    So that criterion (a), like (b), shrinks a surface from its border: a patch that
    qualifies in the middle (over a hole of the other surface) is left alone rather than
    punched out as a hole that nothing would close.
    """
    result = np.zeros_like(mask)
    if not mask.any():
        return result
    chosen, vertices, face_piece, vertex_piece = _pieces(side, mask)
    on_border = side.boundary_vertex_mask()[vertices]
    result[chosen[np.isin(face_piece, vertex_piece[on_border])]] = True
    return result


def _diverging_pieces(side: _TrimmedSurface, mask):
    """The faces of ``mask`` in pieces that touch the border and grow apart from the other surface towards it.

    A piece diverges when its vertices on the border are farther from the other surface,
    on average, than those where it meets the rest of the surface (a flap standing up
    at the rim); a layer that thins steeply to its rim converges and stays.
    """
    result = np.zeros_like(mask)
    if not mask.any():
        return result
    chosen, vertices, face_piece, vertex_piece = _pieces(side, mask)
    on_border = side.boundary_vertex_mask()[vertices]
    # Vertices also used by faces outside the piece: where it meets the rest.
    inner = side.vertex_use[vertices] > np.bincount(side.faces[chosen].ravel(), minlength=len(side.vertices))[vertices]
    inner &= ~on_border
    distance = side.facts.distance[vertices]
    n_pieces = int(face_piece.max()) + 1

    def mean_distance(where):
        count = np.bincount(vertex_piece[where], minlength=n_pieces)
        total = np.bincount(vertex_piece[where], weights=distance[where], minlength=n_pieces)
        return count, np.divide(total, count, out=np.zeros(n_pieces), where=count > 0)

    border_count, border_mean = mean_distance(on_border)
    inner_count, inner_mean = mean_distance(inner)
    diverging = (border_count > 0) & ((inner_count == 0) | (border_mean > inner_mean))
    result[chosen[diverging[face_piece]]] = True
    return result


def _one_sided(side: _TrimmedSurface, vertices) -> np.ndarray:
    """Whether the layer at ``vertices`` of ``side`` looks thick only from ``side`` (tissue, not cartilage).

    Seen back from its closest point p on the other surface, a vertex at distance D
    has ``side`` within ``D cos(theta)`` of p, where theta is the angle between the two
    surfaces over that distance (exactly so for two planes). A genuine layer, however
    thick, tilts by its thickness gradient only, so p sees it about as thick (the
    Lenhart femur's rim beyond 2 mm: 0.92-1.0 D); a tissue flap standing on the rim has
    its foot next to p (the synthetic flaps: 0.05-0.13 D). The test is
    ``back < D cos 45`` (the wall criterion's default angle), judged at the scale of the
    thickness instead of a face, so vertex noise cannot move it.
    """
    if len(vertices) == 0:
        return np.zeros(0, dtype=bool)
    found, _, _ = _closest_on(side, side.facts.closest_point[vertices])
    return found.distance < RIM_TILT_COS * side.facts.distance[vertices]


def _thick_border_faces(side: _TrimmedSurface, d0: float, everywhere: bool = False):
    """Criterion (b): what peeling boundary vertices farther than ``d0`` from the other surface removes.

    Peeling the faces around a far boundary vertex turns its neighbours into boundary
    vertices, so one pass of repeated peeling removes exactly the faces around every far
    vertex connected, through far vertices, to a far boundary vertex: one
    connected-components call instead of one iteration per ring. Unless ``everywhere``
    (the paper's rule), a vertex counts as far only where the layer is also
    :func:`_one_sided` there: a rim thicker than d0 that is cartilage stays. That test
    needs a closest-point search, so it is made only for far vertices connected to the
    border through far vertices (not, say, a thick centre inside a thin ring).
    """
    far = _reaching_border_vertices(side, side.vertex_alive & (side.facts.distance > d0))
    if not everywhere and far.any():
        candidates = np.flatnonzero(far)
        far[candidates] = _one_sided(side, candidates)
        far = _reaching_border_vertices(side, far)
    return side.face_alive & far[side.faces].any(axis=1)


def _reaching_border_vertices(side: _TrimmedSurface, mask) -> np.ndarray:
    """The vertices of ``mask`` connected, through edges between vertices of ``mask``, to a border vertex in it."""
    seeds = mask & side.boundary_vertex_mask()
    if not seeds.any():
        return np.zeros_like(mask)
    index = np.flatnonzero(mask)
    local = np.full(len(mask), -1, dtype=np.int64)
    local[index] = np.arange(len(index))
    edges = side.edges[side.edge_use > 0]
    edges = local[edges[mask[edges].all(axis=1)]]
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])),
                       shape=(len(index), len(index)))
    _, label = connected_components(graph, directed=False)
    reached = np.zeros_like(mask)
    reached[index] = np.isin(label, label[local[seeds]])
    return reached


def _wall_faces(side: _TrimmedSurface, other: _TrimmedSurface, cos_limit: float):
    """Criterion (c): pieces of steep faces that diverge from the other surface at the border.

    A face is steep when its normal makes more than ``arccos(cos_limit)`` with the other
    surface's normal at the closest point of each of its three vertices (the normal of
    the face holding it), in either orientation, by their own normals, and within
    ``normal_radius`` of a face that is steep with both normals at that scale. The
    normals at scale say where a wall is: scanner noise stands up no faces at 1 mm,
    while one-ring normals tilt by up to ~50 degrees at 0.03 mm noise. They also blur
    the wall's edges over about the radius (its foot looks flat, the layer next to it
    steep), so the faces' own normals say which faces it is made of: own-steep faces
    within the radius of a wall at scale, where the normals at scale lean by at least
    half the wall angle (a wall's blurred foot; not the layer beside it, where noise
    alone stands faces up).
    """
    own_steep = side.face_alive & (side.counterpart_cos(other, at_scale=False) < cos_limit).all(axis=1)
    if side.normal_radius == 0 or not own_steep.any():
        return _diverging_pieces(side, own_steep)
    at_scale = side.counterpart_cos(other)
    steep_at_scale = side.face_alive & (at_scale < cos_limit).all(axis=1)
    steep = np.zeros_like(own_steep)
    # Where the normals at scale lean by less than half the wall angle, the surfaces face
    # each other at that scale: an own-steep face there is noise, even next to a wall.
    leaning = (at_scale < np.cos(0.5 * np.arccos(cos_limit))).all(axis=1)
    if steep_at_scale.any():
        candidates = np.flatnonzero(own_steep & leaning)
        wall_vertices = side.vertices[np.unique(side.faces[steep_at_scale])]
        centroids = side.vertices[side.faces[candidates]].mean(axis=1)
        reach, _ = cKDTree(wall_vertices).query(centroids, distance_upper_bound=side.normal_radius)
        steep[candidates[np.isfinite(reach)]] = True
    return _diverging_pieces(side, steep)


def _footprint(side: _TrimmedSurface, other: _TrimmedSurface) -> np.ndarray:
    """(m,) area of each face of ``side`` projected onto ``other`` (see ``TrimResult.footprint``)."""
    return triangle_areas(side.vertices, side.faces) * side.counterpart_cos(other, at_scale=False).mean(axis=1)


def _closest_on_border(side: _TrimmedSurface, other: _TrimmedSurface) -> np.ndarray:
    """Whether each vertex's closest point lies on the border of the (trimmed) other surface."""
    return _on_border(other, side.facts.closest_point, side.facts.closest_face)


def trim_correspondence(vertices_1, faces_1, correspondence_1: Correspondence,
                        vertices_2, faces_2, correspondence_2: Correspondence,
                        d0: float = 2.0, wall_angle_deg: float = WALL_ANGLE_DEG,
                        normal_radius: float = NORMAL_RADIUS_MM, d0_everywhere: bool = False) -> TrimResult:
    """Remove the non-corresponding parts of two facing surfaces (Grabner et al. 2007, 3.5).

    (a) *Different extents* (Fig. 6a): a triangle of one surface whose three vertices
    all have their nearest neighbour on the boundary of the other surface hangs over
    that border and is removed, provided its centroid's closest point is on that border
    too (faces straddling a border that already matches stay). Both directions are
    judged on the untrimmed surfaces, in one pass: judged again against a border that
    trimming has just moved, a layer that thins towards its rim at an angle loses
    another rim of faces on each pass, the two surfaces eroding each other away.
    (b) *Diverging borders* (Fig. 6b): both surfaces are shrunk from their boundaries
    until no boundary vertex is farther than ``d0`` from the other surface (as trimmed
    so far); the interior, however thick, is untouched as long as a closed ring of
    vertices within ``d0`` separates it from the border. Unless ``d0_everywhere``, only
    vertices where the layer looks thick from one side only are peeled (see
    :func:`_one_sided`): tissue on the rim diverges from the other surface, while a
    cartilage rim thicker than ``d0`` (a real knee's, up to ~3 mm) faces it and stays.
    (c) *Tissue walls* (Fig. 6b, below ``d0``): (b) leaves the lowest ``d0`` of a tissue
    flap standing at the rim. The flap is a wall: its faces stand at nearly a right
    angle to the other surface, while a layer's two surfaces are tilted to each other
    only by its thickness gradient (45 degrees is a thickness change of 1 mm per mm). A
    face is steep when its normal makes more than ``wall_angle_deg`` with the other
    surface's normal at each of its vertices' closest points (walls are located with
    normals averaged over ``normal_radius``, so that vertex noise stands up no faces, and
    delimited by the faces' own normals; see ``_wall_faces``); a piece of steep faces
    that reaches the border is removed if it *diverges*: its border vertices are
    farther from the other surface, on average, than its vertices where it meets the
    rest (a flap standing up at the rim). A layer thinning steeply to its rim
    converges and stays. The same test removes the other surface's faces that face
    such a wall (a bone overhang under the flap, whose closest points are on the flap
    and not on the cartilage border, so (a) cannot see it), and with the flap gone (a)
    is judged again and takes the rest of the overhang.

    (b) and (c) are repeated, over both surfaces, until they remove nothing; after each
    pass that removed something, (a) is judged again, for both surfaces from the same
    state, but only for faces facing a border that (b) or (c) has just moved (their
    counterpart was trimmed away or became border), so that borders that already
    matched are not eroded. No criterion punches holes: only pieces reaching the border
    are removed. What is under the flap is not measured: the cartilage it hides, and
    the bone under that, go with it (the flap's width of both areas, but little volume,
    as the layer is thin at its rim).

    Finally, faces left hanging on by a single border vertex are removed (the border
    must be a simple loop for stitching; see :func:`cartpipe.geometry.boundary.unpinched_faces`).

    After each removal, the facts of the vertices whose nearest vertex or closest face
    on the other surface was removed are recomputed (exactly) on what is left; all
    other facts stay exact. The boundary is recomputed from edge use counts each time.

    Parameters
    ----------
    vertices_1, vertices_2 : (n_i, 3) float ndarray
    faces_1, faces_2 : (m_i, 3) int ndarray
    correspondence_1, correspondence_2 : Correspondence
        For each vertex of one surface, the facts about the other (``distance`` kernel).
    d0 : float
        Maximum thickness at the border, in the units of the vertices (mm).
    wall_angle_deg : float
        Criterion (c): faces steeper than this to the other surface are wall (90 turns
        the criterion off).
    normal_radius : float
        Criterion (c) judges face normals at this scale (mm; 0: each face's own normal),
        see :func:`cartpipe.geometry.normals.face_normals_at_scale`.
    d0_everywhere : bool
        Criterion (b) as in the paper: every border vertex beyond ``d0`` is peeled, also
        where the layer is genuinely that thick.

    Returns
    -------
    TrimResult

    Raises
    ------
    SurfacesVanished
        When a surface loses all its faces: by (a), the surfaces do not overlap;
        by (b), no closed ring within ``d0`` exists and d0 is too small for the specimen;
        by (c), the surfaces stand across each other instead of facing each other.

    Examples
    --------
    Two parallel 0.1 mm grids 0.3 mm apart; the second is 1.5 mm long, the first 1 mm:

    >>> def plate(columns, z):
    ...     x, y = np.meshgrid(np.arange(columns + 1) * 0.1, np.arange(11) * 0.1, indexing="ij")
    ...     v = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    ...     a = (np.arange(columns)[:, None] * 11 + np.arange(10)).ravel()
    ...     return v, np.r_[np.c_[a, a + 11, a + 12], np.c_[a, a + 12, a + 1]]
    >>> (v1, f1), (v2, f2) = plate(10, 0.3), plate(15, 0.0)
    >>> def facts(found):
    ...     return Correspondence(found.distance, found.nearest_vertex, found.face, found.point)
    >>> result = trim_correspondence(v1, f1, facts(closest_points_on_mesh(v1, v2, f2)),
    ...                              v2, f2, facts(closest_points_on_mesh(v2, v1, f1)))
    >>> result.removed(EXTENT), result.removed(THICK)
    ((0, 100), (0, 0))

    Exactly the 100 faces of the overhang go.
    """
    surfaces = (_TrimmedSurface(vertices_1, faces_1, correspondence_1, normal_radius),
                _TrimmedSurface(vertices_2, faces_2, correspondence_2, normal_radius))
    recomputed = [0, 0]

    def remove(s, mask, criterion):
        count = surfaces[s].remove(mask, criterion)
        if surfaces[s].n_faces_alive == 0:
            raise SurfacesVanished(criterion, s, d0, wall_angle_deg)
        return count

    def remove_both(masks, criterion):
        # Both masks were judged from the same state before either surface changes.
        return sum(remove(s, masks[s], criterion) for s in (0, 1))

    remove_both([_extent_faces(surfaces[s], surfaces[o]) for s, o in PAIRS], EXTENT)
    for s, o in PAIRS:
        recomputed[s] += len(_refresh(surfaces[s], surfaces[o]))
    # At 90 degrees nothing is steeper: (c) is off.
    cos_limit = np.cos(np.radians(wall_angle_deg)) if wall_angle_deg < 90.0 else 0.0
    passes = 0
    while True:
        passes += 1
        border_before = [side.boundary_vertex_mask().copy() for side in surfaces]
        uncovered = [np.zeros(len(side.vertices), dtype=bool) for side in surfaces]

        def refresh(s, o):
            stale = _refresh(surfaces[s], surfaces[o])
            recomputed[s] += len(stale)
            uncovered[s][stale] = True

        removed = 0
        for s, o in PAIRS:
            refresh(s, o)
            removed += remove(s, _thick_border_faces(surfaces[s], d0, d0_everywhere), THICK)
        for s, o in PAIRS:
            refresh(s, o)
        removed += remove_both([_wall_faces(surfaces[s], surfaces[o], cos_limit) for s, o in PAIRS], WALL)
        if not removed:
            break
        for s, o in PAIRS:
            refresh(s, o)
        # d0 and the walls can uncover an overhang that a thick rim hid from (a) (the
        # bone under a flap has its closest points on the flap): re-judge (a), but only
        # for faces facing a border they have just moved (their counterpart was trimmed
        # away or became border), so borders that already matched are not eroded again.
        facing = []
        for s, o in PAIRS:
            moved_border = surfaces[o].boundary_vertex_mask() & ~border_before[o]
            facing_vertex = uncovered[s] | moved_border[surfaces[s].facts.nearest_vertex]
            facing.append(facing_vertex[surfaces[s].faces].all(axis=1))
        remove_both([_extent_faces(surfaces[s], surfaces[o], facing[s]) for s, o in PAIRS], EXTENT)
        # What (a) has just moved is caught up on, not counted as uncovered: (a) must not
        # feed on itself.
        for s, o in PAIRS:
            recomputed[s] += len(_refresh(surfaces[s], surfaces[o]))
    # Trimming can leave a few faces hanging on by one border vertex; the stitched
    # surface would be pinched there, so they go too.
    for surface in surfaces:
        surface.remove(~unpinched_faces(surface.faces, surface.face_alive, surface.edge_of), PINCH)
    for s, o in PAIRS:
        recomputed[s] += len(_refresh(surfaces[s], surfaces[o]))
    return TrimResult(
        removed_by=tuple(s.removed_by for s in surfaces),
        footprint=tuple(_footprint(surfaces[s], surfaces[o]) for s, o in PAIRS),
        correspondence=tuple(s.facts for s in surfaces),
        passes=passes,
        recomputed=tuple(recomputed),
        closest_on_border=(_closest_on_border(surfaces[0], surfaces[1]),
                           _closest_on_border(surfaces[1], surfaces[0])),
    )


def _correspondence_of(mesh) -> Correspondence:
    fields = mesh.vertex_fields
    return Correspondence(np.asarray(fields["distance"], dtype=np.float64),
                          np.asarray(fields["nearest_vertex"], dtype=np.int64),
                          np.asarray(fields["closest_face"], dtype=np.int64),
                          np.asarray(fields["closest_point"], dtype=np.float64))


def _trimmed(mesh, keep, facts: Correspondence, on_border, other):
    """``mesh`` reduced to ``keep``, its correspondence fields re-indexed to ``other`` trimmed.

    ``other`` is ``(mesh, keep)`` of the other surface; :meth:`Mesh.submesh` keeps the
    used vertices in their order, so new indices are running counts of what is kept.
    """
    trimmed, kept_vertices = mesh.submesh(keep, step="trim_correspondence", return_vertex_index=True)
    other_mesh, other_keep = other
    other_used = np.bincount(other_mesh.faces[other_keep].ravel(), minlength=other_mesh.n_vertices) > 0
    other_vertex_index = np.cumsum(other_used) - 1
    other_face_index = np.cumsum(other_keep) - 1
    fields = {
        "distance": facts.distance[kept_vertices],
        "nearest_vertex": other_vertex_index[facts.nearest_vertex[kept_vertices]],
        "closest_face": other_face_index[facts.closest_face[kept_vertices]],
        "closest_point": facts.closest_point[kept_vertices],
    }
    if "closest_on_boundary" in mesh.vertex_fields:
        fields["closest_on_boundary"] = on_border[kept_vertices]
    return trimmed.with_fields(vertex=fields)


@kernel(
    "trim_correspondence",
    pops=[
        Input("surface", requires_fields=CORRESPONDENCE_FIELDS,
              description="one of two facing surfaces (e.g. cartilage), with `distance` fields"),
        Input("reference", requires_fields=CORRESPONDENCE_FIELDS,
              description="the other surface (e.g. bone, top of the stack), with `distance` fields"),
    ],
    pushes=[
        Output("surface", like="surface", adds_fields=CORRESPONDENCE_FIELDS,
               description="trimmed; fields updated to the trimmed reference"),
        Output("reference", like="reference", adds_fields=CORRESPONDENCE_FIELDS,
               description="trimmed; fields updated to the trimmed surface"),
        Output("faces_trimmed_extent", unit="count",
               description="faces removed from both surfaces for hanging over the other's border"),
        Output("faces_trimmed_d0", unit="count",
               description="faces removed from both surfaces for a border thicker than d0"),
        Output("faces_trimmed_wall", unit="count",
               description="faces removed from both surfaces as a tissue wall at the border, or facing one"),
        Output("surface_trimmed_percent", unit="%",
               description="share of the surface's footprint (after criterion a) that criteria d0 and wall removed"),
        Output("reference_trimmed_percent", unit="%",
               description="share of the reference's footprint (after criterion a) that criteria d0 and wall removed"),
    ],
    params=[
        Param("d0_mm", float, 2.0, description="maximum cartilage thickness at the border",
              unit="mm", min=0.0, exclusive_min=True),
        Param("wall_angle_deg", float, WALL_ANGLE_DEG, unit="deg", min=0.0, max=90.0, exclusive_min=True,
              description="faces at the border steeper than this to the other surface are a tissue wall "
                          "(90: keep walls)"),
        Param("normal_radius_mm", float, NORMAL_RADIUS_MM, unit="mm", min=0.0,
              description="the wall criterion judges normals averaged over this radius, so vertex noise "
                          "finds no walls (0: each face's own normal)"),
        Param("d0_everywhere", bool, False,
              description="the paper's d0 rule: peel every border thicker than d0_mm, also where the layer "
                          "is that thick from both sides (false: only tissue diverging from the other surface)"),
        Param("max_trimmed_percent", float, MAX_TRIMMED_PERCENT, unit="%", min=0.0, max=100.0,
              description="stop (exit 2) when criteria d0 and wall remove more than this share of either "
                          "surface (100: allow any)"),
    ],
)
def trim_correspondence_kernel(ctx, surface, reference, *, d0_mm, wall_angle_deg, normal_radius_mm=NORMAL_RADIUS_MM,
                               d0_everywhere=False, max_trimmed_percent=MAX_TRIMMED_PERCENT):
    """Remove the parts of two facing surfaces that do not correspond (Grabner et al. 2007, 3.5).

    Run after ``distance`` and before ``stitch``. Three criteria, on both surfaces:

    (a) different extents (Fig. 6a): a triangle whose three vertices all have their
    nearest vertex on the border of the other surface hangs over that border and is
    removed (e.g. bone scanned beyond the cartilage rim), if its centre projects onto
    that border too, so that faces straddling a border that already matches stay. Both
    surfaces are judged as they came in, in one pass: judging again against the border
    just trimmed would, where the layer thins to its rim at an angle, take one more rim
    of faces from each surface per pass until both were gone;

    (b) diverging borders (Fig. 6b): then each surface is shrunk from its border until
    no border vertex is farther than ``d0_mm`` from the other surface as trimmed (tissue
    left at the rim makes the layer look thick there), repeated over both until nothing
    changes. The interior is untouched as long as a closed ring within ``d0_mm`` exists;
    if a surface vanishes, d0 is too small for the specimen and the step fails. Only
    where the layer looks thick from one side (tissue standing on the rim diverges from
    the other surface, a genuine rim thicker than d0 faces it; see ``_one_sided``), unless
    ``d0_everywhere`` asks for the paper's rule;

    (c) tissue walls (Fig. 6b, the part of a flap below d0): what (b) leaves of a flap
    stands on the other surface as a wall, while a layer's surfaces are tilted to each
    other only by its thickness gradient. Faces steeper than ``wall_angle_deg`` (45:
    1 mm of thickness per mm) to the other surface, at all three vertices' closest
    points, with both normals averaged over ``normal_radius_mm`` (so that scanner noise
    does not stand faces up), are removed in pieces that reach the border and diverge there (their border
    vertices farther from the other surface than where they meet the rest): the flap,
    and the bone facing it (an overhang under a flap has its closest points on the flap,
    not on the cartilage border, so (a) does not see it). A rim that thins steeply
    converges and stays. Repeated with (b); after each pass that removed something, (a)
    is judged again for the faces facing a border (b) or (c) has just moved, which takes
    the rest of such an overhang. The cartilage hidden under a flap, and the bone under
    it, go with the flap: about the flap's width of both areas, little volume.

    No criterion punches holes: only pieces reaching the border are removed.

    After each removal the nearest vertex and closest point are recomputed, exactly,
    for the vertices whose nearest vertex or closest face was removed (the others stay
    exact), so the ``distance`` fields of both outputs describe the trimmed partner
    (``nearest_vertex`` and ``closest_face`` index it, ``closest_on_boundary`` refers to
    its new border). A few faces left hanging on by one border vertex are removed at
    the end, so that each border is a simple loop for ``stitch``. The report gives the
    faces each criterion removed and the area removed, per surface.

    Criteria (b) and (c) remove tissue at the rim, a thin band of the joint. When they
    remove more than ``max_trimmed_percent`` (20 %) of either surface's footprint (its
    area projected onto the other surface, after (a): a tall tissue wall covers little
    of the joint), trimming has run into the cartilage itself (d0 below the specimen's
    rim thickness with ``d0_everywhere``, or noise), and the step fails with the figures
    rather than publish a fraction of the layer. Both shares are pushed, for ``batch``.
    """
    result = _run_trimming(surface, reference, d0_mm, wall_angle_deg, normal_radius_mm, d0_everywhere)
    meshes = (surface, reference)
    outputs = [_trimmed(meshes[s], result.keep[s], result.correspondence[s], result.closest_on_border[s],
                        (meshes[o], result.keep[o])) for s, o in PAIRS]
    for mesh, removed_by, recomputed in zip(meshes, result.removed_by, result.recomputed):
        removed = np.flatnonzero(removed_by != KEPT)
        areas = np.bincount(removed_by[removed], weights=triangle_areas(mesh.vertices, mesh.faces[removed]),
                            minlength=len(CRITERIA) + 1)
        counts = np.bincount(removed_by, minlength=len(CRITERIA) + 1)
        facts = {"vertices_recomputed": recomputed}
        for code, name in CRITERIA.items():
            facts[f"faces_trimmed_{name}"] = int(counts[code])
            facts[f"area_trimmed_{name}_mm2"] = float(areas[code])
        ctx.note(**{f"{mesh.label}_{key}": value for key, value in facts.items()})
        if len(removed):
            ctx.log(f"{mesh.label}: removed " + ", ".join(
                f"{areas[code]:.3g} mm^2 by {name}" for code, name in CRITERIA.items()))
    shares = result.trimmed_share()
    ctx.note(d0_passes=result.passes, **{f"{mesh.label}_trimmed_percent": share for mesh, share in zip(meshes, shares)})
    _check_trimmed_share(meshes, result, shares, max_trimmed_percent, d0_mm, d0_everywhere)
    return (*outputs, sum(result.removed(EXTENT)), sum(result.removed(THICK)), sum(result.removed(WALL)), *shares)


def _check_trimmed_share(meshes, result, shares, limit, d0_mm, d0_everywhere):
    """KernelError when criteria (b) and (c) took more than ``limit`` percent of either surface."""
    over = [f"{share:.0f} % of {mesh.label!r}" for mesh, share in zip(meshes, shares) if share > limit]
    if not over:
        return
    by = []
    for code, name in ((THICK, "d0"), (WALL, "wall")):
        taken = [float(fp[rb == code].sum()) for rb, fp in zip(result.removed_by, result.footprint)]
        if any(taken):
            by.append(f"{name} " + " / ".join(f"{a:.0f}" for a in taken) + " mm^2")
    if d0_everywhere and result.removed(THICK) != (0, 0):
        hint = (f"the rim is thicker than d0_mm = {d0_mm:g} mm: raise d0_mm or drop d0_everywhere; "
                f"or set max_trimmed_percent=100 to accept this trimming")
    else:
        hint = ("check the scans for noise (denoise_iterations) and try a larger normal_radius_mm; "
                "or set max_trimmed_percent=100 to accept this trimming")
    raise KernelError(f"trimming criteria d0 and wall removed {' and '.join(over)} (limit {limit:g} %; "
                      f"footprint removed of {meshes[0].label} / {meshes[1].label}: {', '.join(by)}): the "
                      f"result would measure only part of the layer", hint=hint)


def _run_trimming(surface, reference, d0_mm, wall_angle_deg, normal_radius_mm, d0_everywhere):
    try:
        return trim_correspondence(surface.vertices, surface.faces, _correspondence_of(surface),
                                   reference.vertices, reference.faces, _correspondence_of(reference),
                                   d0=d0_mm, wall_angle_deg=wall_angle_deg, normal_radius=normal_radius_mm,
                                   d0_everywhere=d0_everywhere)
    except SurfacesVanished as exc:
        hint = ("raise d0_mm above the border thickness of this specimen (the thickness the "
                "surfaces have at their rim)" if exc.criterion == THICK
                else "check that both surfaces are in the same frame and units (registration)")
        raise KernelError(exc.message_for(repr((surface, reference)[exc.index].label)), hint=hint) from None
