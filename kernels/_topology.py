"""Edge-level topology facts shared by several kernels (vectorized, no per-face loops)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    """

    boundary_edges: int
    nonmanifold_edges: int
    inconsistent_edges: int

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


def _undirected_edge_ids(faces: np.ndarray):
    """For every directed edge, an id of its undirected edge, plus how often each id occurs.

    One int64 key per edge and a 1-D sort: ~30x faster than ``np.unique(axis=0)`` on 300k faces.
    """
    directed = directed_edges(faces)
    low, high = directed.min(axis=1), directed.max(axis=1)
    keys = low * (np.int64(high.max()) + 1 if len(high) else 1) + high
    _, ids, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return directed, ids.ravel(), counts


def edge_report(faces: np.ndarray) -> EdgeReport:
    """Count boundary, non-manifold and inconsistently wound edges.

    Parameters
    ----------
    faces : (m, 3) int ndarray

    Returns
    -------
    EdgeReport

    Examples
    --------
    >>> edge_report(np.array([[0, 1, 2]])).boundary_edges
    3
    """
    directed, ids, counts = _undirected_edge_ids(faces)
    # +1 when the edge is walked low->high, -1 otherwise: a consistently wound
    # interior edge sums to 0 over its two faces.
    direction = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    direction_sum = np.bincount(ids, weights=direction, minlength=len(counts))
    return EdgeReport(
        boundary_edges=int(np.count_nonzero(counts == 1)),
        nonmanifold_edges=int(np.count_nonzero(counts > 2)),
        inconsistent_edges=int(np.count_nonzero((counts == 2) & (direction_sum != 0))),
    )


def boundary_edge_mask(faces: np.ndarray) -> np.ndarray:
    """(3m,) bool: which directed edges of :func:`directed_edges` lie on the boundary."""
    _, ids, counts = _undirected_edge_ids(faces)
    return counts[ids] == 1


def boundary_vertex_mask(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n,) bool: vertices that lie on at least one boundary edge."""
    directed = directed_edges(faces)
    mask = np.zeros(n_vertices, dtype=bool)
    mask[directed[boundary_edge_mask(faces)].ravel()] = True
    return mask
