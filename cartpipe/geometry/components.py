"""Edge-connected components of a triangle mesh, the largest one, and pieces joined only by duplicate vertices.

Method: docs/methods/components.md
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.boundary import edge_connected_face_labels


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
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    return vertex_label[faces[:, 0]]


def largest_component_mask(faces: np.ndarray, n_vertices: int, face_labels: np.ndarray | None = None):
    """Faces of the edge-connected component with the most faces (the first such on a tie).

    Method: docs/methods/components.md

    Parameters
    ----------
    faces : (m, 3) int ndarray
    n_vertices : int
    face_labels : (m,) int ndarray, optional
        ``edge_connected_face_labels(faces)``, when already at hand.

    Returns
    -------
    mask : (m,) bool ndarray
    n_components : int
    """
    labels = edge_connected_face_labels(faces) if face_labels is None else face_labels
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



def substantial_pieces(face_labels: np.ndarray, face_areas: np.ndarray, min_part_fraction: float):
    """The pieces holding at least ``min_part_fraction`` of the largest piece's area.

    Parameters
    ----------
    face_labels : (m,) int ndarray
        Piece of every face, 0..k-1 (e.g. ``edge_connected_face_labels``).
    face_areas : (m,) float ndarray
    min_part_fraction : float
        0 keeps every piece, 1 only the largest (and any of equal area).

    Returns
    -------
    kept : (j,) int ndarray
        Labels of the pieces kept, ascending.
    rank : (k,) int ndarray
        Of every piece, its place among the kept pieces by decreasing area (0: the
        largest; ties keep label order), -1 for the others.
    area : (k,) float ndarray
        Area of every piece.

    Examples
    --------
    >>> kept, rank, area = substantial_pieces(np.array([0, 0, 1, 2]), np.array([1.0, 1.0, 0.05, 1.5]), 0.05)
    >>> kept.tolist(), rank.tolist()
    ([0, 2], [0, -1, 1])
    """
    area = np.bincount(face_labels, weights=face_areas)
    kept = np.flatnonzero(area >= min_part_fraction * area.max())
    rank = np.full(len(area), -1)
    rank[kept[np.argsort(-area[kept], kind="stable")]] = np.arange(len(kept))
    return kept, rank, area
