"""Stitching two facing open surfaces into one closed surface (Grabner et al. 2007, Section 3.6).

:func:`stitch_surfaces` closes them with a strip made by :func:`recursive_stitch` (the
paper's Algorithm 1); :func:`border_piece` picks the part of a surface that its longest
border encloses; :func:`manifold_status` asks manifold3d whether the result is closed, as an
optional second opinion to :func:`cartpipe.geometry.topology.prove_closed_manifold`.
Method: docs/methods/stitching.md

References
----------
Grabner, M., Trobin, W., Rüther, M., Bischof, H., Wozelka, R., Millington, S., Jammernegg, A.
(2007). Measurement of human cartilage geometry. Section 3.6 and Algorithm 1
(/work/shared/papers/grabner-2007-measurement-of-human-cartilage-geometry.txt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import loop_vector_area
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.topology import prove_closed_manifold

# Below this |cos| between the two surfaces' vector areas, their relative orientation is
# not decidable from the borders (e.g. two patches meeting at a right angle).
MIN_ORIENTATION_COSINE = 0.5


def recursive_stitch(points_p: np.ndarray, points_r: np.ndarray) -> np.ndarray:
    """Triangulate the strip between two closed polygons by recursive subdivision (Algorithm 1).

    Method: docs/methods/stitching.md#algorithm-1

    Parameters
    ----------
    points_p : (n, 3) float ndarray
        First polygon, n >= 3.
    points_r : (m, 3) float ndarray
        Second polygon, m >= 3, running around in the same sense as the first.

    Returns
    -------
    (n + m, 3) int ndarray
        Triangles indexing the stacked polygons (``0..n-1``: P, ``n..n+m-1``: R). Every
        edge of P is used once, walked backwards (``P[i+1] -> P[i]``), every edge of R
        once, walked forwards, so the strip continues, with consistent winding, a surface
        whose border runs along P forwards and along R backwards.

    Examples
    --------
    >>> square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> recursive_stitch(square + [0, 0, 1], square).tolist()
    [[1, 0, 4], [3, 2, 6], [2, 1, 5], [0, 3, 7], [4, 5, 1], [6, 7, 3], [5, 6, 2], [7, 4, 0]]
    """
    from scipy.spatial import cKDTree

    points_p = np.asarray(points_p, dtype=np.float64)
    points_r = np.asarray(points_r, dtype=np.float64)
    n, m = len(points_p), len(points_r)
    if min(n, m) < 3:
        raise ValueError(f"each polygon needs at least 3 vertices, got {n} and {m}")
    gap, nearest = cKDTree(points_r).query(points_p)
    start_p = int(np.argmin(gap))
    start_r = int(nearest[start_p])
    # Unrolled polygons: position k is vertex (start + k) % size, positions 0 and size coincide.
    label_p = (start_p + np.arange(n + 1)) % n
    label_r = (start_r + np.arange(m + 1)) % m
    unrolled_p, unrolled_r = points_p[label_p], points_r[label_r]

    lo_p, hi_p = np.array([0]), np.array([n])
    lo_r, hi_r = np.array([0]), np.array([m])
    triangles = []
    while len(lo_p):
        size_p, size_r = hi_p - lo_p, hi_r - lo_r
        split_p = (size_p > size_r) & (size_p >= 2)
        split_r = (size_p <= size_r) & (size_r >= 2)
        leaf = ~(split_p | split_r)
        triangles.append(_leaf_triangles(lo_p[leaf], hi_p[leaf], lo_r[leaf], hi_r[leaf],
                                         unrolled_p, unrolled_r, n))
        mid_p = (lo_p + hi_p) // 2
        mid_r = (lo_r + hi_r) // 2
        # Never split again at the cut (positions 0 and n are both P's start vertex): a
        # rung from there would let one vertex take the whole other polygon and the strip
        # would run over the cut a second time.
        mid_r[split_p] = _closest_in_range(unrolled_p[mid_p[split_p]], unrolled_r,
                                           np.maximum(lo_r[split_p], 1), np.minimum(hi_r[split_p], m - 1))
        mid_p[split_r] = _closest_in_range(unrolled_r[mid_r[split_r]], unrolled_p,
                                           np.maximum(lo_p[split_r], 1), np.minimum(hi_p[split_r], n - 1))
        split = ~leaf
        lo_p, hi_p = np.r_[lo_p[split], mid_p[split]], np.r_[mid_p[split], hi_p[split]]
        lo_r, hi_r = np.r_[lo_r[split], mid_r[split]], np.r_[mid_r[split], hi_r[split]]
    strip = np.concatenate(triangles)
    # Back from unrolled positions (R's n + 1 after P's) to polygon indices (R stacked after P).
    stacked = np.r_[label_p, n + label_r]
    return stacked[strip]


def _closest_in_range(targets, points, lo, hi):
    """For each target, the index in ``lo[i]..hi[i]`` (inclusive) of the closest of ``points``.

    Ties go to the lowest index. One segmented reduction over all ranges at once.
    """
    if len(lo) == 0:
        return lo
    lengths = hi - lo + 1
    owner = np.repeat(np.arange(len(lo)), lengths)
    first = np.cumsum(lengths) - lengths
    index = lo[owner] + np.arange(lengths.sum()) - first[owner]
    d2 = np.sum((points[index] - targets[owner]) ** 2, axis=1)
    best = np.minimum.reduceat(d2, first)
    hits = np.flatnonzero(d2 == best[owner])
    first_hit = hits[np.r_[True, owner[hits][1:] != owner[hits][:-1]]]
    return index[first_hit]


def _leaf_triangles(lo_p, hi_p, lo_r, hi_r, unrolled_p, unrolled_r, n):
    """Triangles of the segments whose larger side is one edge, in unrolled positions (R after P)."""
    r_lo, r_hi = n + 1 + lo_r, n + 1 + hi_r
    edge_p = hi_p > lo_p
    edge_r = hi_r > lo_r
    both = edge_p & edge_r
    only_p = edge_p & ~edge_r
    only_r = edge_r & ~edge_p
    # Quad P[lo] P[hi] R[hi] R[lo]: cut along the shorter diagonal.
    diagonal_lo_hi = (np.sum((unrolled_p[lo_p] - unrolled_r[hi_r]) ** 2, axis=1)
                      < np.sum((unrolled_p[hi_p] - unrolled_r[lo_r]) ** 2, axis=1))
    a = both & diagonal_lo_hi
    b = both & ~diagonal_lo_hi
    return np.concatenate([
        np.c_[hi_p[only_p], lo_p[only_p], r_lo[only_p]],
        np.c_[r_lo[only_r], r_hi[only_r], lo_p[only_r]],
        np.c_[hi_p[a], lo_p[a], r_hi[a]], np.c_[r_lo[a], r_hi[a], lo_p[a]],
        np.c_[hi_p[b], lo_p[b], r_lo[b]], np.c_[r_lo[b], r_hi[b], hi_p[b]],
    ]).astype(np.int64)


@dataclass(frozen=True)
class StitchedSurface:
    """A closed surface made of two open surfaces and the strip between their borders.

    Attributes
    ----------
    vertices : (n1 + n2, 3) float ndarray
        Vertices of surface 1, then of surface 2.
    faces : (m1 + m2 + k1 + k2, 3) int ndarray
        Faces of surface 1, of surface 2, then the strip; outward normals.
    part : (len(faces),) int ndarray
        0 for faces of surface 1, 1 for surface 2, 2 for the strip.
    second_flipped : bool
        Whether surface 2 was flipped (the two surfaces were oriented the same way).
    inverted : bool
        Whether all faces were reversed at the end to make the normals point outwards.
    volume : float
        Enclosed volume (positive).
    """

    vertices: np.ndarray
    faces: np.ndarray
    part: np.ndarray
    second_flipped: bool
    inverted: bool
    volume: float


def stitch_surfaces(vertices_1, faces_1, loop_1, vertices_2, faces_2, loop_2) -> StitchedSurface:
    """Close two facing open surfaces into one surface, with a strip between their borders.

    Surface 2 is flipped when both face the same way, and every face is reversed when the
    closed surface's volume comes out negative.
    Method: docs/methods/stitching.md#orientation

    Parameters
    ----------
    vertices_1, vertices_2 : (n_i, 3) float ndarray
    faces_1, faces_2 : (m_i, 3) int ndarray
    loop_1, loop_2 : (k_i,) int ndarray
        The border of each surface, ordered along its face winding (:func:`boundary_loops`).

    Returns
    -------
    StitchedSurface

    Raises
    ------
    ValueError
        When the relative orientation of the two surfaces cannot be decided (their
        vector areas are nearly perpendicular or zero).

    Examples
    --------
    Two unit squares one above the other close into a unit cube:

    >>> square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> faces = np.array([[0, 1, 2], [0, 2, 3]])
    >>> loop = np.array([0, 1, 2, 3])
    >>> cube = stitch_surfaces(square + [0, 0, 1], faces, loop, square, faces, loop)
    >>> round(cube.volume, 12), cube.second_flipped, len(cube.faces)
    (1.0, True, 12)
    """
    vertices_1 = np.asarray(vertices_1, dtype=np.float64)
    vertices_2 = np.asarray(vertices_2, dtype=np.float64)
    faces_1 = np.asarray(faces_1, dtype=np.int64)
    faces_2 = np.asarray(faces_2, dtype=np.int64)
    # Relative to the loop's first vertex, so that a far-away origin costs no digits.
    area_1 = loop_vector_area(vertices_1[loop_1] - vertices_1[loop_1[0]])
    area_2 = loop_vector_area(vertices_2[loop_2] - vertices_2[loop_2[0]])
    norms = np.linalg.norm(area_1) * np.linalg.norm(area_2)
    cosine = float(area_1 @ area_2 / norms) if norms > 0 else 0.0
    if abs(cosine) < MIN_ORIENTATION_COSINE:
        raise ValueError(
            f"cannot tell how the two surfaces face each other: their mean normals are "
            f"{np.degrees(np.arccos(np.clip(cosine, -1, 1))):.0f} degrees apart")
    second_flipped = cosine > 0
    # The strip walks surface 1's border backwards; it must walk surface 2's border (as
    # wound in the closed surface) backwards too, which is the original loop if flipped.
    loop_r = np.asarray(loop_2) if second_flipped else np.asarray(loop_2)[::-1]
    n_1 = len(vertices_1)
    strip = np.r_[loop_1, n_1 + loop_r][recursive_stitch(vertices_1[loop_1], vertices_2[loop_r])]
    faces = np.concatenate([faces_1, (faces_2[:, ::-1] if second_flipped else faces_2) + n_1, strip])
    vertices = np.concatenate([vertices_1, vertices_2])
    volume = enclosed_volume(vertices, faces)
    inverted = volume < 0
    if inverted:
        faces = faces[:, ::-1]
    part = np.repeat([0, 1, 2], [len(faces_1), len(faces_2), len(strip)])
    return StitchedSurface(vertices, np.ascontiguousarray(faces), part, bool(second_flipped),
                           bool(inverted), abs(volume))


def closed_surface_problems(surface: StitchedSurface, verify: bool = False):
    """Why a stitched surface is not a closed, oriented surface of positive volume, if it is not.

    Parameters
    ----------
    surface : StitchedSurface
    verify : bool
        Also ask manifold3d (:func:`manifold_status`); its genus is then the one returned.

    Returns
    -------
    problems : list of str
        Empty when the surface is proven closed, oriented and of positive volume.
    genus : int
    pinched_vertices : int
        Vertices where closed pieces touch (:func:`~cartpipe.geometry.topology.prove_closed_manifold`).
    opposite_pairs : int
        Pairs of opposite faces on the same three vertices, which the proof sets aside (their
        edges are non-manifold in the edge counts).

    Raises
    ------
    ImportError
        With ``verify`` when manifold3d is not installed.

    Examples
    --------
    >>> square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> faces, loop = np.array([[0, 1, 2], [0, 2, 3]]), np.array([0, 1, 2, 3])
    >>> closed_surface_problems(stitch_surfaces(square + [0, 0, 1], faces, loop, square, faces, loop))
    ([], 0, 0, 0)
    """
    proof = prove_closed_manifold(surface.vertices, surface.faces)
    problems, genus = list(proof.problems), proof.genus
    if verify:
        problem, genus = manifold_status(surface.vertices, surface.faces)
        problems += [problem] if problem else []
    problems += ["zero volume"] if surface.volume <= 0 else []
    return problems, genus, proof.pinched_vertices, proof.opposite_pairs


def concatenate_surfaces(surfaces):
    """One vertex and one face array holding several meshes side by side.

    Parameters
    ----------
    surfaces : sequence of ((n_i, 3) float ndarray, (m_i, 3) int ndarray)
        Vertices and faces of each mesh.

    Returns
    -------
    vertices : (sum n_i, 3) float ndarray
    faces : (sum m_i, 3) int ndarray
        The faces of each mesh, indexing its vertices in the stacked array.

    Examples
    --------
    >>> triangle = (np.eye(3), np.array([[0, 1, 2]]))
    >>> concatenate_surfaces([triangle, triangle])[1].tolist()
    [[0, 1, 2], [3, 4, 5]]
    """
    offsets = np.cumsum([0] + [len(vertices) for vertices, _ in surfaces[:-1]])
    return (np.vstack([vertices for vertices, _ in surfaces]),
            np.vstack([faces + offset for (_, faces), offset in zip(surfaces, offsets)]))


def manifold_status(vertices: np.ndarray, faces: np.ndarray):
    """Whether manifold3d accepts a mesh as a closed oriented 2-manifold, and its genus.

    The mesh is handed over in float64 (``Mesh64``) with its own vertex indices, so
    nothing is merged or rounded: the check is on exactly this topology.

    Returns
    -------
    problem : str or None
        manifold3d's error status when it refuses the mesh, else None.
    genus : int

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> manifold_status(v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    (None, 0)
    >>> manifold_status(v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2]]))
    ('manifold3d status NotManifold', 0)
    """
    import manifold3d  # optional check (``verify: true``): imported on use only

    mesh = manifold3d.Mesh64(vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
                             tri_verts=np.ascontiguousarray(faces, dtype=np.uint32))
    # manifold3d 3.x returns a Manifold with an error status; 4.x raises ManifoldError instead.
    refused = getattr(manifold3d, "ManifoldError", None) or ()
    try:
        solid = manifold3d.Manifold(mesh)
    except refused as exc:
        return f"manifold3d status {_status_name(exc)}", 0
    status = solid.status()
    if status != manifold3d.Error.NoError or solid.is_empty():
        return f"manifold3d status {status.name}", 0
    return None, int(solid.genus())


def _status_name(error) -> str:
    """The manifold3d 3.x status name for a 4.x ManifoldError ('Not manifold' -> 'NotManifold')."""
    return "".join(word[:1].upper() + word[1:] for word in str(error).split()) or type(error).__name__


def border_piece(faces: np.ndarray, loops: list, loop_length: np.ndarray, face_labels: np.ndarray) -> np.ndarray:
    """The faces of the edge-connected piece that the longest border encloses.

    Parameters
    ----------
    faces : (m, 3) int ndarray
    loops : list of (k,) int ndarray
        Boundary loops along the face winding (:func:`cartpipe.geometry.boundary.boundary_loops`).
    loop_length : (len(loops),) float ndarray
        Their lengths (:func:`cartpipe.geometry.boundary.loop_lengths`).
    face_labels : (m,) int ndarray
        Edge-connected component of every face.

    Returns
    -------
    (m,) bool ndarray

    Examples
    --------
    >>> faces = np.array([[0, 1, 2], [3, 4, 5]])
    >>> loops = [np.array([0, 1, 2]), np.array([3, 4, 5])]
    >>> border_piece(faces, loops, np.array([3.0, 1.0]), np.array([0, 1])).tolist()
    [True, False]
    """
    longest = loops[int(np.argmax(loop_length))]
    # The face walking the border's first edge lies in the piece the border encloses.
    walks = np.any((faces == longest[0]) & (np.roll(faces, -1, axis=1) == longest[1]), axis=1)
    return face_labels == face_labels[np.flatnonzero(walks)[0]]
