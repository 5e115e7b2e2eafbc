"""``largest_component``: keep the mesh of interest (Grabner et al. 2007, Section 3.1)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from cartpipe import Input, Output, kernel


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
    """Faces of the component with the most faces (the first such on a tie).

    Returns
    -------
    mask : (m,) bool ndarray
    n_components : int
    """
    labels = face_components(faces, n_vertices)
    counts = np.bincount(labels)
    return labels == int(np.argmax(counts)), int(np.count_nonzero(counts))


@kernel("largest_component", pops=[Input("mesh")], pushes=[Output("mesh", like="mesh")])
def largest_component(ctx, mesh):
    """Keep only the largest connected component (by face count); drop loose fragments.

    Scanners return the surface of interest plus loose pieces (other tissue,
    reflections). Components are vertex-connected. The step report says how many
    components and faces were dropped.
    """
    mask, n_components = largest_component_mask(mesh.faces, mesh.n_vertices)
    dropped_faces = int(mesh.n_faces - mask.sum())
    ctx.note(components=n_components, components_dropped=n_components - 1, faces_dropped=dropped_faces)
    if dropped_faces:
        ctx.log(f"{mesh.label}: dropped {n_components - 1} components ({dropped_faces} faces)")
        return mesh.submesh(mask, step="largest_component")
    return mesh
