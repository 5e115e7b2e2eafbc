"""Deviation of a scanned surface from a reference surface, along its normals or to the closest point.

:func:`surface_deviation` gives the thickness vector at every vertex of one scan to another
scan of the same surface (Ateshian et al. 1991, Type II precision).
Method: docs/methods/precision.md#type-ii-precision-the-papers-index-and-the-node-index

References
----------
Ateshian GA, Soslowsky LJ, Mow VC (1991). Quantitation of articular surface topography and
cartilage thickness in knee joints using stereophotogrammetry. J Biomech 24(8):761-776.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_normals
from cartpipe.geometry.closest_point import TriangleMeshIndex, closest_on_boundary
from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.pseudo_normals import pseudo_normals
from cartpipe.geometry.vertex_geometry import area_weighted_normal_sums

DEVIATION_METHODS = ("ray", "closest")


@dataclass(frozen=True)
class SurfaceDeviation:
    """Thickness vectors from the vertices of one scan to another scan (one row per vertex).

    Attributes
    ----------
    valid : (n,) bool ndarray
        Vertices compared (finite ``distance``).
    distance : (n,) ndarray
        Signed length: positive where the target lies on the side the source normals
        point to; NaN where the vertex was excluded.
    vector : (n, 3) ndarray
        Thickness vector, tip on the target minus the vertex (NaN rows where excluded).
    corner_weight_square : (n,) ndarray
        Sum of the squared barycentric weights of the tip in its target triangle: 1 on a
        target vertex, 1/3 at a triangle centre (NaN where excluded).
    excluded_far : int
        Vertices whose target lies farther than the limit (or that no ray reached).
    excluded_rim : int
        Vertices whose closest target point lies on the target's boundary (method
        ``closest``: the scans do not overlap there), and vertices no face uses (both
        methods) or without a normal (``ray``: none, or a knife edge whose faces turn by
        more than about 120 degrees around it).

    Examples
    --------
    >>> found = SurfaceDeviation(np.array([0.1, np.nan]), np.zeros((2, 3)), np.ones(2), 1, 0)
    >>> found.valid.tolist()
    [True, False]
    """

    distance: np.ndarray
    vector: np.ndarray
    corner_weight_square: np.ndarray
    excluded_far: int
    excluded_rim: int

    @property
    def valid(self) -> np.ndarray:
        """Vertices compared: those with a finite distance."""
        return np.isfinite(self.distance)


def deviation_index(vertices, faces, method="ray"):
    """The query structure :func:`surface_deviation` needs of a target scan, to build once.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    method : {"ray", "closest"}

    Returns
    -------
    RayCaster or TriangleMeshIndex

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
    >>> type(deviation_index(v, f, "closest")).__name__
    'TriangleMeshIndex'
    """
    if method == "ray":
        return RayCaster(vertices, faces)
    if method == "closest":
        return TriangleMeshIndex(vertices, faces)
    raise ValueError(f"method must be one of {DEVIATION_METHODS}, not {method!r}")


def surface_deviation(vertices, faces, target_vertices, target_faces, *, method="ray", max_distance=1.0,
                      target_index=None) -> SurfaceDeviation:
    """The thickness vector from every vertex of a scan to a second scan of the same surface.

    ``method="ray"`` follows the vertex normal both ways (the paper's eq. 4),
    ``method="closest"`` takes the exact closest point, signed by the target face normal;
    closest points on the target's border are non-overlap.
    Method: docs/methods/precision.md#type-ii-precision-the-papers-index-and-the-node-index

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        The source scan (consistently wound); its vertices used by no face are excluded.
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
        The target scan, in the same frame.
    method : {"ray", "closest"}
    max_distance : float
        Deviations larger than this (either sign) are excluded as non-overlap.
    target_index : RayCaster or TriangleMeshIndex, optional
        :func:`deviation_index` of the target for ``method`` (build it once per target).

    Returns
    -------
    SurfaceDeviation

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [10, 0, 0], [0, 10, 0]]); f = np.array([[0, 1, 2]])
    >>> inner = np.array([[2., 2, 0], [4, 2, 0], [2, 4, 0]])
    >>> surface_deviation(inner, f, v + [0, 0, 0.1], f).distance.round(9).tolist()
    [0.1, 0.1, 0.1]
    >>> surface_deviation(inner, f, v - [0, 0, 0.1], f, method="closest").distance.round(9).tolist()
    [-0.1, -0.1, -0.1]
    """
    import trimesh

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    target_vertices = np.asarray(target_vertices, dtype=np.float64)
    target_faces = np.asarray(target_faces, dtype=np.int64)
    tips = {"ray": _ray_tips, "closest": _closest_tips}.get(method)
    if tips is None:
        raise ValueError(f"method must be one of {DEVIATION_METHODS}, not {method!r}")
    tip, face, signed, far, rim = tips(vertices, faces, target_vertices, target_faces, max_distance, target_index)
    valid = ~(far | rim)
    distance = np.where(valid, signed, np.nan)
    vector = np.where(valid[:, None], tip - vertices, np.nan)
    weights = np.clip(trimesh.triangles.points_to_barycentric(target_vertices[target_faces[face[valid]]],
                                                              tip[valid]), 0.0, 1.0)
    weight_square = np.full(len(vertices), np.nan)
    weight_square[valid] = np.sum(weights ** 2, axis=1) / np.sum(weights, axis=1) ** 2
    return SurfaceDeviation(distance, vector, weight_square, int(np.count_nonzero(far & ~rim)),
                            int(np.count_nonzero(rim)))


#: A vertex whose faces' area-weighted normals sum to less than this share of their total length
#: (they turn by more than about 120 degrees around it: a knife edge) has no normal: excluded as rim.
KNIFE_EDGE_CANCELLATION = 0.5
#: Rays are cast again from this far beside the vertex (relative to the target's size): a ray through a
#: target vertex or edge can slip between its faces in the tracer's float32 (2 of 5992 vertices of a
#: hip cartilage compared with itself), the one beside it cannot.
BESIDE_RELATIVE = 1e-5


def _ray_tips(vertices, faces, target_vertices, target_faces, max_distance, caster):
    """Tips on the target where the line along each vertex normal crosses it nearest the vertex.

    Cast forwards and backwards from the vertex, each up to ``max_distance``, and the same from a
    point :data:`BESIDE_RELATIVE` of the target's size beside it; the nearest hit is the tip. (The
    first crossing from ``max_distance`` behind the vertex is the far side of a closed solid thinner
    than that: two copies of one hip cartilage solid gave a -0.37 mm mean.)

    Returns tips, hit faces, signed distances along the normal, and the far / rim masks.
    """
    caster = caster or RayCaster(target_vertices, target_faces)
    face_normals = triangle_normals(vertices, faces)
    sums = area_weighted_normal_sums(vertices, faces, face_normals)
    summed = normal_lengths(sums)  # vertex_normals' lengths, bit for bit
    normals = np.divide(sums, summed[:, None], out=np.zeros_like(sums), where=summed[:, None] > 0)
    # A knife edge (a solid's thin rim: faces turning by 150 degrees around the vertex) has no
    # normal to cast along: its area-weighted normal sum nearly cancels. Three such vertices of a
    # hip cartilage solid gave deviations of -0.46 to -0.64 mm (their surface lay 0.004-0.026 mm
    # away) and raised a Type II index from 7.0 to 10.4 um.
    total = np.bincount(faces.ravel(), weights=np.repeat(np.linalg.norm(face_normals, axis=1), 3),
                        minlength=len(vertices))
    rim = ~(summed > 0) | (summed < KNIFE_EDGE_CANCELLATION * total)
    signed, face = np.full(len(vertices), np.nan), np.full(len(vertices), -1, dtype=np.int64)
    cast = np.flatnonzero(~rim)
    direction = normals[cast]
    helper = np.where(np.abs(direction[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    beside = np.cross(direction, helper)
    beside /= np.maximum(np.linalg.norm(beside, axis=1, keepdims=True), np.finfo(float).tiny)
    size = float(np.ptp(target_vertices, axis=0).max()) if len(target_vertices) else 0.0
    best, best_face = np.full(len(cast), np.nan), np.full(len(cast), -1, dtype=np.int64)
    for origin in (vertices[cast], vertices[cast] + BESIDE_RELATIVE * size * beside):
        for sign in (1.0, -1.0):
            along, hit = caster.first_hit(origin, sign * direction, max_distance)
            nearer = np.isfinite(along) & ~(np.abs(best) <= along)  # NaN compares False
            best[nearer], best_face[nearer] = sign * along[nearer], hit[nearer]
    signed[cast], face[cast] = best, best_face
    return vertices + np.nan_to_num(signed)[:, None] * normals, face, signed, face < 0, rim


def _closest_tips(vertices, faces, target_vertices, target_faces, max_distance, index):
    """Exact closest target points; those on the target's boundary mark non-overlap.

    Returns tips, closest faces, distances signed by the target's pseudo-normal there
    (:func:`cartpipe.geometry.pseudo_normals.pseudo_normals`), and the far / rim masks.
    """
    index = index or TriangleMeshIndex(target_vertices, target_faces)
    found = index.exact(vertices, with_nearest_vertex=False)
    rim = closest_on_boundary(target_faces, len(target_vertices), found.face, found.barycentric)
    rim |= ~np.isin(np.arange(len(vertices)), faces)
    # Signed by the pseudo-normal of the feature the closest point lies on: a face's own normal signs a
    # point beside a sharp edge wrongly.
    normal = pseudo_normals(target_vertices, target_faces, found.face, found.barycentric)
    side = np.sign(np.einsum("ij,ij->i", found.point - vertices, normal))
    far = ~(found.distance <= max_distance)
    return found.point, found.face, side * found.distance, far, rim


