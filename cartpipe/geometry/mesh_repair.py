"""The documented clean-up of a dirty scan: duplicates, slivers, non-manifold edges, winding.

Method: docs/methods/repair.md

References
----------
Cignoni P, Callieri M, Corsini M, Dellepiane M, Ganovelli F, Ranzuglia G (2008). MeshLab: an
open-source mesh processing tool. Eurographics Italian Chapter Conference, 129-136.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.topology import edge_report, edge_table

INSTALL_HINT = ("install it with pip install 'cartpipe[repair]': MeshLab's filters, about 290 MB; "
                "its Linux wheels need glibc 2.35 or newer, e.g. Ubuntu 22.04, Debian 12")


def repair_mesh(vertices: np.ndarray, faces: np.ndarray, merge_tolerance_mm: float = 1e-6):
    """Merge close vertices, drop zero-area/duplicate faces and non-manifold edges, split non-manifold
    vertices, orient coherently. Method: docs/methods/repair.md

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    merge_tolerance_mm : float
        Vertices closer than this are merged.

    Returns
    -------
    vertices : (k, 3) float ndarray
    faces : (l, 3) int ndarray

    Raises
    ------
    ImportError
        pymeshlab is not installed (:data:`INSTALL_HINT` says how).

    Examples
    --------
    A square with one flipped triangle, one zero-area face and a duplicate vertex:

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 4, 2], [0, 1, 1]])
    >>> vertices, faces = repair_mesh(v, f)
    >>> len(vertices), faces.tolist()
    (4, [[0, 1, 2], [2, 3, 0]])
    """
    import pymeshlab  # optional (the ``repair`` extra): imported on use

    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    if merge_tolerance_mm > 0:
        meshset.meshing_merge_close_vertices(threshold=pymeshlab.PureValue(merge_tolerance_mm))
    meshset.meshing_remove_duplicate_faces()
    meshset.meshing_remove_null_faces()
    # Not MeshLab's non-manifold edge repair: it can keep a fin and drop the surface under it.
    merged = meshset.current_mesh()
    faces_kept = merged.face_matrix()[~faces_on_nonmanifold_edges(merged.face_matrix())]
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=merged.vertex_matrix(), face_matrix=faces_kept))
    # a vertex where two surface pieces touch is split, so largest_component can tell the pieces apart
    meshset.meshing_repair_non_manifold_vertices(vertdispratio=0)
    meshset.meshing_remove_unreferenced_vertices()
    before = meshset.current_mesh().face_matrix().copy()
    if len(before) == 0:
        return meshset.current_mesh().vertex_matrix().astype(np.float64), before.astype(np.int64).reshape(-1, 3)
    meshset.meshing_re_orient_faces_coherently()
    repaired = meshset.current_mesh()
    new_vertices = repaired.vertex_matrix().astype(np.float64)
    new_faces = repaired.face_matrix().astype(np.int64)
    if edge_report(new_faces).is_closed_oriented_manifold:
        if enclosed_volume(new_vertices, new_faces) < 0:
            new_faces = new_faces[:, ::-1]
    else:
        # Keep the input's majority orientation: coherent re-orientation may have followed a flipped seed.
        kept_same = _same_winding(before, new_faces)
        if kept_same < 0.5:
            new_faces = new_faces[:, ::-1]
    return new_vertices, np.ascontiguousarray(new_faces)


def unmerged_border_vertices(vertices: np.ndarray, faces: np.ndarray, merge_tolerance_mm: float):
    """Border vertices that lie on another one within the coordinates' float32 rounding, but over the tolerance.

    A soup whose copies of a vertex were written in float32 (binary STL, PLY ``float``) far from the
    origin differs by the rounding there, 6e-5 mm at a CT hip's 824 mm: over the default merge
    tolerance, so it stays a soup and the next step stops on its boundary edges.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        The repaired mesh.
    merge_tolerance_mm : float
        The tolerance the vertices were merged with.

    Returns
    -------
    count : int
        Border vertices within ``precision`` of another border vertex (0 when ``precision`` is
        not above the tolerance).
    precision : float
        Eight float32 steps at the largest coordinate (mm): the tolerance that merges them.

    Examples
    --------
    Two triangles meeting along an edge whose copies differ by 1e-4 mm, 800 mm from the origin:

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 1e-4], [0, 1, 0], [1, 1, 0]]) + 800
    >>> count, precision = unmerged_border_vertices(v, np.array([[0, 1, 2], [3, 5, 4]]), 1e-6)
    >>> count, round(precision, 6)
    (4, 0.000488)
    """
    from cartpipe.geometry.topology import boundary_vertex_mask

    precision = 8.0 * float(np.spacing(np.float32(np.abs(vertices).max()))) if len(vertices) else 0.0
    border = np.flatnonzero(boundary_vertex_mask(faces, len(vertices)))
    if precision <= merge_tolerance_mm or len(border) < 2:
        return 0, precision
    from scipy.spatial import cKDTree

    pairs = cKDTree(vertices[border]).query_pairs(precision, output_type="ndarray")
    return int(len(np.unique(pairs))), precision


def faces_on_nonmanifold_edges(faces: np.ndarray) -> np.ndarray:
    """Faces with an edge that three or more faces share.

    Removing all of them separates a fin or flap from the surface it stood on (then a
    loose piece, which ``largest_component`` drops) and leaves in the surface a hole of
    the faces around that edge only (which ``fill_holes`` closes).

    Parameters
    ----------
    faces : (m, 3) int ndarray

    Returns
    -------
    (m,) bool ndarray

    Examples
    --------
    >>> faces_on_nonmanifold_edges(np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 1, 5]])).tolist()
    [True, True, True, False]
    """
    edge_of, _ = edge_table(faces)
    uses = np.bincount(edge_of)
    return (uses[edge_of] > 2).reshape(3, -1).any(axis=0)


def _same_winding(before: np.ndarray, after: np.ndarray) -> float:
    """Fraction of faces (matched by vertex set, same order of rows) whose cyclic order is unchanged."""
    rotations = [after, np.roll(after, 1, axis=1), np.roll(after, 2, axis=1)]
    same = np.zeros(len(after), dtype=bool)
    for rotated in rotations:
        same |= (rotated == before).all(axis=1)
    return float(same.mean())
