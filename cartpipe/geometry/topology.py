"""Edge-level topology of a triangle mesh: directed and undirected edges, and the edge report that
decides whether a mesh is a closed oriented 2-manifold (vectorized, no per-face loops).

These functions compute; they remember nothing. :class:`cartpipe.Mesh` owns the results for its
faces (``mesh.edge_table``, ``mesh.edge_report``), computed once, and passes them back in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class EdgeReport:
    """Counts that decide whether a triangle mesh is a closed, oriented 2-manifold.

    Attributes
    ----------
    boundary_edges : int
        Undirected edges used by exactly one face.
    nonmanifold_edges : int
        Undirected edges used by three or more faces.
    inconsistent_edges : int
        Interior edges whose two faces traverse them in the same direction (flipped winding).
    boundary_edge : (3m,) bool ndarray
        Which directed edges of :func:`directed_edges` lie on the boundary.
    """

    boundary_edges: int
    nonmanifold_edges: int
    inconsistent_edges: int
    boundary_edge: np.ndarray

    @property
    def closed(self) -> bool:
        return self.boundary_edges == 0

    @property
    def is_closed_oriented_manifold(self) -> bool:
        return self.boundary_edges == 0 and self.nonmanifold_edges == 0 and self.inconsistent_edges == 0

    def problems(self) -> str:
        parts = []
        if self.boundary_edges:
            parts.append(f"{self.boundary_edges} boundary edges (holes or an open border)")
        if self.nonmanifold_edges:
            parts.append(f"{self.nonmanifold_edges} non-manifold edges")
        if self.inconsistent_edges:
            parts.append(f"{self.inconsistent_edges} edges with inconsistent winding")
        return ", ".join(parts) or "none"


def directed_edges(faces: np.ndarray) -> np.ndarray:
    """The (3m, 2) directed edges (a->b, b->c, c->a) of an (m, 3) face array."""
    faces = np.asarray(faces, dtype=np.int64)
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def edge_table(faces: np.ndarray, n_vertices: int | None = None):
    """Undirected edges of a face array, found through integer keys (no row-wise ``unique``).

    The arrays returned are read-only (a Mesh shares them with its sub-meshes).

    Parameters
    ----------
    faces : (m, 3) int ndarray
    n_vertices : int, optional
        Number of vertices; defaults to ``faces.max() + 1``.

    Returns
    -------
    edge_of : (3m,) int ndarray
        For every directed edge of :func:`directed_edges` (row
        ``c * m + f`` is the edge leaving corner ``c`` of face ``f``), its undirected edge.
    edges : (E, 2) int ndarray
        Undirected edges, smaller vertex first, sorted.

    Examples
    --------
    >>> edge_of, edges = edge_table(np.array([[0, 1, 2], [2, 1, 3]]))
    >>> edges.tolist()
    [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    >>> np.bincount(edge_of).tolist()
    [1, 1, 2, 1, 1]
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if n_vertices is None:
        n_vertices = int(faces.max()) + 1 if faces.size else 0

    directed = directed_edges(faces)
    low = directed.min(axis=1)
    high = directed.max(axis=1)
    # Any bound above the largest index orders the keys alike: the table depends on the faces only.
    unique_keys, edge_of = np.unique(low * n_vertices + high, return_inverse=True)
    edges = np.stack([unique_keys // n_vertices, unique_keys % n_vertices], axis=1)
    return _read_only(edge_of.ravel()), _read_only(edges)


def edge_report(faces: np.ndarray, edge_of: np.ndarray | None = None) -> EdgeReport:
    """Count boundary, non-manifold and inconsistently wound edges.

    Parameters
    ----------
    faces : (m, 3) int ndarray
    edge_of : (3m,) int ndarray, optional
        ``edge_table(faces)[0]``, when already at hand.

    Returns
    -------
    EdgeReport

    Examples
    --------
    >>> edge_report(np.array([[0, 1, 2]])).boundary_edges
    3
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    directed = directed_edges(faces)
    ids = edge_table(faces)[0] if edge_of is None else edge_of
    counts = np.bincount(ids) if len(ids) else np.zeros(0, dtype=np.int64)
    # +1 when the edge is walked low->high, -1 otherwise: a consistently wound
    # interior edge sums to 0 over its two faces.
    direction = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    direction_sum = np.bincount(ids, weights=direction, minlength=len(counts))
    return EdgeReport(
        boundary_edges=int(np.count_nonzero(counts == 1)),
        nonmanifold_edges=int(np.count_nonzero(counts > 2)),
        inconsistent_edges=int(np.count_nonzero((counts == 2) & (direction_sum != 0))),
        boundary_edge=_read_only(counts[ids] == 1),
    )


def boundary_edge_mask(faces: np.ndarray) -> np.ndarray:
    """(3m,) bool: which directed edges of :func:`directed_edges` lie on the boundary."""
    return edge_report(faces).boundary_edge


def boundary_vertex_mask(faces: np.ndarray, n_vertices: int, edges: EdgeReport | None = None) -> np.ndarray:
    """(n,) bool: vertices that lie on at least one boundary edge.

    ``edges``: the :func:`edge_report` of ``faces``, when the caller has it.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    on_boundary = (edges or edge_report(faces)).boundary_edge.reshape(3, -1)
    mask = np.zeros(n_vertices, dtype=bool)
    # Directed edge k of a face runs from its corner k to corner k + 1 (directed_edges' order).
    for k in range(3):
        mask[faces[on_boundary[k], k]] = True
        mask[faces[on_boundary[k], (k + 1) % 3]] = True
    return mask
