"""``largest_component``: keep the mesh of interest (Grabner et al. 2007, Section 3.1)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from cartpipe import Input, KernelError, Output, kernel
from cartpipe.kernels._boundary import edge_connected_face_labels


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label of every face (faces sharing a vertex are connected).

    Parameters
    ----------
    faces : (m, 3) int ndarray
    n_vertices : int

    Returns
    -------
    (m,) int ndarray
        Component labels, 0-based, in no particular order.

    Examples
    --------
    >>> face_components(np.array([[0, 1, 2], [3, 4, 5]]), 6).tolist()
    [0, 1]
    """
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    return vertex_label[faces[:, 0]]


def largest_component_mask(faces: np.ndarray, n_vertices: int):
    """Faces of the edge-connected component with the most faces (the first such on a tie).

    Faces are connected when they share an edge, so a piece touching the surface at a
    single vertex (a non-manifold vertex: debris, a flap) is a component of its own.

    Returns
    -------
    mask : (m,) bool ndarray
    n_components : int
    """
    labels = edge_connected_face_labels(faces)
    counts = np.bincount(labels)
    return labels == int(np.argmax(counts)), int(np.count_nonzero(counts))


def components_joined_by_coincident_vertices(vertices: np.ndarray, faces: np.ndarray) -> int:
    """How many vertices sit exactly on a vertex of another component.

    An unmerged export (every face with its own corners) is one surface split into
    as many components as faces; keeping the largest would keep a single triangle.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    int
        Vertices whose position is shared with a vertex of a different component.

    Examples
    --------
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> components_joined_by_coincident_vertices(V, np.array([[0, 1, 2], [3, 5, 4]]))
    2
    """
    vertex_label = np.full(len(vertices), -1)
    vertex_label[faces.ravel()] = np.repeat(face_components(faces, len(vertices)), 3)
    _, position = np.unique(vertices, axis=0, return_inverse=True)
    smallest = np.full(position.max() + 1, np.iinfo(np.int64).max)
    np.minimum.at(smallest, position, np.where(vertex_label >= 0, vertex_label, smallest.max()))
    used = vertex_label >= 0
    return int(np.count_nonzero(used & (smallest[position] != vertex_label)))


def refuse_unmerged_export(mesh, pieces: str, consequence: str, step: str):
    """Exit 2 when a mesh's pieces touch through duplicate vertices (an unmerged export), naming the fix."""
    coincident = components_joined_by_coincident_vertices(mesh.vertices, mesh.faces)
    if coincident:
        raise KernelError(
            f"mesh {mesh.label!r} falls apart into {pieces} that touch through {coincident} duplicate vertices "
            f"(an unmerged export: faces do not share their corners); {consequence}",
            hint=f"add a `repair` step before {step} (it merges duplicate vertices)")


@kernel("largest_component", pops=[Input("mesh")], pushes=[Output("mesh", like="mesh")])
def largest_component(ctx, mesh):
    """Keep only the largest connected component (by face count); drop loose fragments.

    Scanners return the surface of interest plus loose pieces (other tissue,
    reflections). Components are edge-connected: a piece that touches the surface
    at a single vertex is dropped like any other fragment. The step report says how many
    components and faces were dropped. If most faces would be dropped and the
    components touch through duplicate vertices (an unmerged export), the mesh is
    refused: run ``repair`` first.
    """
    mask, n_components = largest_component_mask(mesh.faces, mesh.n_vertices)
    dropped_faces = int(mesh.n_faces - mask.sum())
    if dropped_faces > mesh.n_faces / 2:
        refuse_unmerged_export(mesh, f"{n_components} components",
                               f"keeping the largest would keep {int(mask.sum())} of {mesh.n_faces} faces",
                               "largest_component")
    ctx.note(components=n_components, components_dropped=n_components - 1, faces_dropped=dropped_faces)
    if dropped_faces:
        ctx.log(f"{mesh.label}: dropped {n_components - 1} components ({dropped_faces} faces)")
        return mesh.submesh(mask, step="largest_component")
    return mesh
