"""Edge-level topology facts shared by several kernels (vectorized, no per-face loops)."""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

# Edge tables, edge reports and components of the most recently seen face arrays, by
# content digest. A pipeline asks for the same mesh's edges in many steps
# (largest_component, fill_holes, distance, trimming, stitch: 18 tables and 6 reports for
# the volume pipeline, 1.8 s at 2 x 300k faces), mostly for the two surfaces it is working
# on; two entries keep that reuse (volume pipeline, 2 x 300k: same time as four) and
# 20-30 MB less at the peak (each is about 20 MB at 300k faces, 35 MB for a stitched 600k).
_REMEMBERED: OrderedDict = OrderedDict()
_REMEMBERED_MESHES = 2


def remembered(faces: np.ndarray, what: str, compute):
    """``compute(faces)``, or its result from an earlier call with the same face array contents.

    For facts that depend on the faces alone (``faces`` a C-contiguous int64 (m, 3) array);
    ``what`` names the fact. Results are shared between callers: return read-only arrays.
    """
    key = (hashlib.blake2b(faces.data, digest_size=20).digest(), faces.shape[0])
    entry = _REMEMBERED.setdefault(key, {})
    _REMEMBERED.move_to_end(key)
    if len(_REMEMBERED) > _REMEMBERED_MESHES:
        _REMEMBERED.popitem(last=False)
    if what not in entry:
        entry[what] = compute(faces)
    return entry[what]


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

    Tables of recently seen face arrays are remembered by a digest of their contents, so
    asking again for the same faces costs only the digest; the arrays returned are read-only.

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

    def compute(faces):
        directed = directed_edges(faces)
        low = directed.min(axis=1)
        high = directed.max(axis=1)
        unique_keys, edge_of = np.unique(low * n_vertices + high, return_inverse=True)
        edges = np.stack([unique_keys // n_vertices, unique_keys % n_vertices], axis=1)
        return _read_only(edge_of.ravel()), _read_only(edges)

    # Any bound above the largest index orders the keys alike: the table depends on the faces only.
    return remembered(faces, "edge_table", compute)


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
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    return remembered(faces, "edge_report", _count_edges)


def _count_edges(faces: np.ndarray) -> EdgeReport:
    directed = directed_edges(faces)
    ids, _ = edge_table(faces)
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
