"""Surface B of a contact measurement: closest points, its border, the signed gap of points of A to it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.chord_sag import chord_sag
from cartpipe.geometry.closest_point import ClosestPoints, TriangleMeshIndex, closest_on_boundary
from cartpipe.geometry.topology import EdgeReport, edge_report
from cartpipe.geometry.vertex_geometry import vertex_normals


class OpposingSurface:
    """Surface B prepared for contact queries: closest points, border, face normals.

    Whether a closest point lies on B's border is :func:`cartpipe.geometry.closest_point.closest_on_boundary`
    (a border edge or a border vertex, barycentric tolerance 1e-9).

    Parameters
    ----------
    vertices : (p, 3) float ndarray
    faces : (q, 3) int ndarray
    edges : cartpipe.geometry.topology.EdgeReport, optional
        Precomputed edge facts of ``faces``.
    """

    def __init__(self, vertices, faces, edges: EdgeReport | None = None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.index = TriangleMeshIndex(self.vertices, self.faces)
        self.edges = edges or edge_report(self.faces)
        self._border_index = None
        self._chord_sag = None

    def face_normals(self, face) -> np.ndarray:
        """Normals (twice the area long) of the faces ``face``: asked for the few it needs, not all."""
        return triangle_normals(self.vertices, self.faces[face])

    def chord_sag(self) -> np.ndarray:
        """Per face, a bound of how far it departs from the smooth surface (:func:`cartpipe.geometry.chord_sag.chord_sag`)."""
        if self._chord_sag is None:
            self._chord_sag = chord_sag(self.vertices, self.faces, vertex_normals(self.vertices, self.faces))
        return self._chord_sag

    def border_index(self) -> TriangleMeshIndex:
        """Closest-point index of the border polyline (its segments as degenerate triangles)."""
        if self._border_index is None:
            # The border edges alone, in directed_edges' order (row c * m + f runs from corner c of
            # face f to corner c + 1), without building all 3m directed edges to pick a few.
            row = np.flatnonzero(self.edges.boundary_edge)
            corner, face = np.divmod(row, len(self.faces))
            segments = np.column_stack([self.faces[face, corner], self.faces[face, (corner + 1) % 3]])
            self._border_index = TriangleMeshIndex(self.vertices, np.column_stack([segments, segments[:, 1]]))
        return self._border_index


@dataclass(frozen=True)
class SignedGap:
    """Signed gap from points of A to surface B (Grabner Fig. 9, steps 2 and 3).

    Attributes
    ----------
    gap : (n,) float ndarray
        ``|q - p|`` signed by ``(q - p) . n_A(p)``: positive where B lies ahead along A's
        outward normal (a gap), negative where B lies behind (the surfaces interpenetrate).
    past_border : (n,) bool ndarray
        The closest point q lies on B's border (an edge used by one face, or a border
        vertex): p lies beyond B's extent, the gap means nothing there (step 3).
    closest : ClosestPoints
        The closest points on B.
    """

    gap: np.ndarray
    past_border: np.ndarray
    closest: ClosestPoints

    def as_pair(self):
        """``(gap, past_border)``."""
        return self.gap, self.past_border

    def take(self, rows) -> "SignedGap":
        """The results for the points ``rows`` (an index array), in that order."""
        return SignedGap(self.gap[rows], self.past_border[rows], self.closest.take(rows))


def signed_gap(points, normals, surface: OpposingSurface) -> SignedGap:
    """Signed gap from points with outward normals to surface B.

    Parameters
    ----------
    points : (n, 3) float ndarray
        Vertices of A.
    normals : (n, 3) float ndarray
        A's outward unit vertex normals (pointing towards B where the surfaces face).
    surface : OpposingSurface
        Surface B.

    Returns
    -------
    SignedGap

    Notes
    -----
    The magnitude is the exact distance to B, so the gap is continuous across
    ``gap = 0`` whatever the sign there; it differs from the gap measured along A's
    normal by the factor ``cos`` of the angle between the normals (``1 - 2e-3`` at 4
    degrees), so the iso-lines ``gap = eps1`` hardly move.
    """
    closest = surface.index.exact(points, with_nearest_vertex=False)
    ahead = np.einsum("ij,ij->i", closest.point - points, normals)
    gap = np.where(ahead < 0, -closest.distance, closest.distance)
    on_border = closest_on_boundary(surface.faces, len(surface.vertices), closest.face, closest.barycentric,
                                    edges=surface.edges)
    return SignedGap(gap, on_border, closest)


def across_border(points, normals, gap: SignedGap, surface: OpposingSurface, *, deep=np.inf, facing_cos=0.5):
    """Margin to B's border, and the gap continued past it, at corners of triangles the border crosses.

    The margin is a signed distance to B's border measured along B: inside, the distance
    from the closest point on B to B's border polyline; past the border (closest point
    on the border), minus the offset of the point from the border across B's normal
    there. Both tend to 0 at the border line from either side, at the rate the foot of
    the point moves across it, so the linear interpolation of the margin places the
    border inside a triangle to second order.

    Past the border the distance to B is a distance to its rim, not a gap. The gap
    there is continued as the height of the point over the plane of B's face at the
    rim (normal oriented against A's), which equals the gap at the border line, so the
    ``eps`` iso-lines of the triangles the border crosses are not bent by the rim.

    Parameters
    ----------
    points : (k, 3) float ndarray
        Points of A (the corners of triangles that B's border crosses).
    normals : (k, 3) float ndarray
        A's unit normals there.
    gap : SignedGap
        Of ``points`` against B.
    surface : OpposingSurface
        Surface B.
    deep : float
        A continued overlap at least this deep (eps2) at a point whose normal does not oppose
        the rim plane's within ``arccos(facing_cos)`` is read as a gap: the point does not face
        B there (a side wall's corner), as A's points inside the border are read
        (:func:`cartpipe.geometry.contact.measure.measure_contact`). Mixed, the two drew a
        false contact band through the triangle between a +7.8 mm corner and a -7.6 mm one
        (the Lenhart tibia against the femur, Loop-subdivided: ``max_overlap`` = eps2).
    facing_cos : float

    Returns
    -------
    margin : (k,) float ndarray
        >= 0 inside B's border, <= 0 past it.
    gap : (k,) float ndarray
        The signed gap, continued past the border.
    """
    margin = np.empty(len(points))
    continued = np.array(gap.gap, dtype=np.float64)
    past = gap.past_border
    if (~past).any():
        margin[~past] = surface.border_index().exact(gap.closest.point[~past], with_nearest_vertex=False).distance
    if past.any():
        normal = surface.face_normals(gap.closest.face[past])
        normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), np.finfo(float).tiny)
        normal *= -np.sign(np.einsum("ij,ij->i", normal, normals[past]))[:, None]
        offset = points[past] - gap.closest.point[past]
        height = np.einsum("ij,ij->i", offset, normal)
        margin[past] = -np.linalg.norm(offset - height[:, None] * normal, axis=1)
        # normal . A's normal <= 0 by the orientation above; beside when A's normal is more than
        # arccos(facing_cos) from opposing it.
        beside = (height <= -deep) & (np.einsum("ij,ij->i", normal, normals[past]) > -facing_cos)
        continued[past] = np.where(beside, -height, height)
    return margin, continued
