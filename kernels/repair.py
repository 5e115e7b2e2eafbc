"""``repair``: the documented clean-up of a dirty scan (duplicates, slivers, non-manifold edges, winding)."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.diagnose import diagnose
from cartpipe.geometry.topology import edge_table

REPAIR_COUNTS = ("duplicate_vertices", "degenerate_faces", "duplicate_faces", "nonmanifold_edges",
                 "inconsistent_edges", "unreferenced_vertices")


def repair_mesh(vertices: np.ndarray, faces: np.ndarray, merge_tolerance_mm: float = 1e-6):
    """Merge close vertices, drop zero-area/duplicate faces and non-manifold edges, split non-manifold
    vertices, orient coherently.

    Uses MeshLab's filters (pymeshlab), except for non-manifold edges: every face on
    one is removed (:func:`faces_on_nonmanifold_edges`). The orientation of the result follows the
    majority of the input's faces (and is outward for a closed surface), so a
    few flipped patches are corrected without turning the whole mesh over.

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
    """
    pymeshlab = _pymeshlab()
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    if merge_tolerance_mm > 0:
        meshset.meshing_merge_close_vertices(threshold=pymeshlab.PureValue(merge_tolerance_mm))
    meshset.meshing_remove_duplicate_faces()
    meshset.meshing_remove_null_faces()
    # MeshLab's own non-manifold edge repair keeps two of the faces on such an edge, and
    # on a fin standing on a surface edge it kept the fin and removed the surface face.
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
    if diagnose(new_vertices, new_faces)["closed"]:
        from cartpipe.geometry.enclosed_volume import enclosed_volume

        if enclosed_volume(new_vertices, new_faces) < 0:
            new_faces = new_faces[:, ::-1]
    else:
        # Keep the input's majority orientation: coherent re-orientation may have followed a flipped seed.
        kept_same = _same_winding(before, new_faces)
        if kept_same < 0.5:
            new_faces = new_faces[:, ::-1]
    return new_vertices, np.ascontiguousarray(new_faces)


INSTALL_HINT = ("install it with pip install 'cartpipe[repair]': MeshLab's filters, about 290 MB; "
                "its Linux wheels need glibc 2.35 or newer, e.g. Ubuntu 22.04, Debian 12")


def _pymeshlab():
    """pymeshlab, an optional dependency (the ``repair`` extra) that only this kernel needs."""
    try:
        import pymeshlab
    except ImportError:
        raise KernelError("the repair kernel needs pymeshlab, which is not installed",
                          hint=INSTALL_HINT) from None
    return pymeshlab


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


@kernel(
    "repair",
    pops=[Input("mesh")],
    pushes=[Output("mesh", like="mesh")],
    params=[Param("merge_tolerance_mm", float, 1e-6, unit="mm", min=0,
                  description="merge vertices closer than this")],
)
def repair(ctx, mesh, *, merge_tolerance_mm):
    """Clean a dirty scan: merge duplicate vertices, remove zero-area, duplicate and non-manifold faces, fix winding.

    Put it right after ``load``, before ``largest_component`` and ``fill_holes``: every
    face on an edge shared by three or more faces is removed, which leaves a fin or flap
    loose (``largest_component`` drops it) and a small hole in the surface under it
    (``fill_holes`` closes it). Every count it fixes is in the step report
    (``before`` and ``after``), so a paper can state what was changed. Per-vertex
    fields do not survive (vertices are renumbered); run it before kernels that add fields.

    Needs pymeshlab, an optional dependency: ``pip install 'cartpipe[repair]'``.
    """
    before = diagnose(mesh.vertices, mesh.faces)
    vertices, faces = repair_mesh(mesh.vertices, mesh.faces, merge_tolerance_mm)
    if len(faces) == 0:
        raise KernelError(f"mesh {mesh.label!r} has no faces left after repair",
                          hint="the file holds only degenerate or non-manifold faces; check it with `cartpipe inspect`")
    after = diagnose(vertices, faces)
    ctx.note(before={k: before[k] for k in REPAIR_COUNTS}, after={k: after[k] for k in REPAIR_COUNTS},
             faces_removed=before["faces"] - after["faces"])
    if mesh.vertex_fields:
        ctx.warn(f"repair renumbers vertices; dropped fields {', '.join(mesh.vertex_fields)}")
    return mesh.replace(vertices=vertices, faces=faces, vertex_fields={}, face_fields={}, step="repair")
