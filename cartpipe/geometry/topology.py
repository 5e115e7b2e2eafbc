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

    Every directed edge gets the key ``low * n_vertices + high`` of its two vertices; one
    sort of the keys puts the uses of each edge next to each other, so that the rank of a
    key among the distinct keys numbers its edge (edges are numbered in key order).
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
    if faces.size == 0:
        return _read_only(np.zeros(0, dtype=np.int64)), _read_only(np.zeros((0, 2), dtype=np.int64))
    # Corner-major, as directed_edges: row c * m + f runs from corner c of face f to corner c + 1.
    tail, head = faces.T.ravel(), faces[:, [1, 2, 0]].T.ravel()
    # Any bound above the largest index orders the keys alike: the table depends on the faces only.
    keys = np.minimum(tail, head)
    keys *= n_vertices
    keys += np.maximum(tail, head)
    order, sorted_keys = _sort_with_positions(keys, n_vertices * n_vertices)
    first_use = np.empty(len(keys), dtype=bool)
    first_use[0] = True
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=first_use[1:])
    unique_keys = sorted_keys[first_use]
    rank = np.cumsum(first_use, dtype=np.int64)
    rank -= 1
    edge_of = np.empty(len(keys), dtype=np.int64)
    edge_of[order] = rank
    edges = np.empty((len(unique_keys), 2), dtype=np.int64)
    np.divmod(unique_keys, n_vertices, out=(edges[:, 0], edges[:, 1]))
    return _read_only(edge_of), _read_only(edges)


def _sort_with_positions(keys: np.ndarray, bound: int):
    """(order, keys[order]) with ``keys`` sorted, for non-negative keys below ``bound``.

    When a key and its position fit in 63 bits together, one value sort of
    ``key << bits | position`` replaces an argsort (a value sort is the faster of the two)
    and leaves the positions in the low bits.
    """
    position_bits = max(1, (len(keys) - 1).bit_length())
    if (max(bound, 1) - 1).bit_length() + position_bits > 63:
        order = np.argsort(keys)
        return order, keys[order]
    packed = keys << position_bits
    packed |= np.arange(len(keys), dtype=np.int64)
    packed.sort()
    return packed & ((1 << position_bits) - 1), packed >> position_bits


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



@dataclass(frozen=True)
class ClosedManifoldProof:
    """The outcome of :func:`prove_closed_manifold`.

    Attributes
    ----------
    problems : tuple of str
        Why the mesh is not a closed, oriented surface (empty when it is).
    genus : int
        ``1 - (V - E + F) / 2``, a vertex counted once per fan of faces around it (0 for a
        sphere, 1 for a torus, -1 for two separate spheres); 0 when there are problems.
    pinched_vertices : int
        Vertices whose faces form more than one fan: closed pieces touching at a vertex.
    opposite_pairs : int
        Pairs of faces on the same three vertices with opposite windings (a flat sheet
        that encloses nothing), left out of the genus.
    """

    problems: tuple
    genus: int = 0
    pinched_vertices: int = 0
    opposite_pairs: int = 0

    @property
    def proven(self) -> bool:
        return not self.problems


def prove_closed_manifold(vertices: np.ndarray, faces: np.ndarray) -> ClosedManifoldProof:
    """Prove that a triangle mesh is a closed, consistently oriented surface, or say why not.

    Closed, edge-manifold, consistently wound, one fan of faces around every vertex (else
    ``pinched_vertices``), opposite pairs of faces left out; linear time.
    Method: docs/methods/stitching.md#the-proof-that-the-result-is-closed

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    ClosedManifoldProof

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> prove_closed_manifold(v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])).genus
    0
    >>> prove_closed_manifold(v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2]])).problems
    ('3 boundary edges (holes or an open border)',)

    References
    ----------
    Botsch, M., Kobbelt, L., Pauly, M., Alliez, P., Levy, B. (2010). Polygon Mesh Processing,
    Section 1.3 (two-manifolds, halfedge pairing, Euler formula).
    """
    from scipy.sparse import csr_matrix

    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n, m = len(vertices), len(faces)
    if m == 0:
        return ClosedManifoldProof(("no faces",))
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        return ClosedManifoldProof((f"{int(np.count_nonzero(~finite))} vertices with non-finite coordinates",))
    if faces.min() < 0 or faces.max() >= n:
        return ClosedManifoldProof((f"face indices outside 0..{n - 1}",))
    index = np.int32 if 3 * m < np.iinfo(np.int32).max else np.int64
    # Corner 3 f + c: the corner c of face f, and the directed edge leaving it. Face-major
    # numbering keeps the corners of neighbouring faces close in memory.
    tail, head = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    # Entries hold corner number + 1; a repeated directed edge is summed into one entry.
    forward = csr_matrix((np.arange(1, 3 * m + 1, dtype=index), (tail, head)), shape=(n, n))
    backward = forward.T.tocsr()
    backward.sort_indices()
    matched = (forward.nnz == 3 * m and not np.any(tail == head)
               and np.array_equal(forward.indptr, backward.indptr)
               and np.array_equal(forward.indices, backward.indices))
    if not matched:
        report = edge_report(faces)
        if not report.is_closed_oriented_manifold:
            return ClosedManifoldProof((report.problems(),))
        degenerate = int(np.count_nonzero((tail == head).reshape(m, 3).any(axis=1)))
        return ClosedManifoldProof((f"{degenerate} faces that use a vertex twice",))
    reverse = np.empty(3 * m, dtype=index)
    reverse[forward.data - 1] = backward.data - 1
    across = (reverse // 3).reshape(m, 3)  # the face across each edge of every face
    opposite = (across[:, 0] == across[:, 1]) | (across[:, 1] == across[:, 2]) | (across[:, 0] == across[:, 2])
    if opposite.any():
        pairs = int(np.count_nonzero(opposite)) // 2
        if opposite.all():
            return ClosedManifoldProof((f"the surface is {pairs} pairs of opposite faces on the same three "
                                        "vertices: it encloses nothing",))
        rest = prove_closed_manifold(vertices, faces[~opposite])
        return ClosedManifoldProof(rest.problems, rest.genus, rest.pinched_vertices, pairs + rest.opposite_pairs)
    # Around the vertex at corner c of face f, the next corner is where the reverse of the
    # edge entering corner c (the edge leaving corner c + 2) leaves the same vertex.
    successor = reverse.reshape(m, 3)[:, [2, 0, 1]].ravel()
    valence = np.diff(forward.indptr)
    used = np.flatnonzero(valence)
    # Row v of the matrix lists the corners at vertex v: its first entry starts the walk.
    start = forward.data[forward.indptr[used]] - 1
    single = _single_fans(successor, start, valence[used])
    fans = len(used) if single else _count_cycles(successor, int(valence.max()))
    euler = fans - 3 * m // 2 + m
    return ClosedManifoldProof((), 1 - euler // 2, fans - len(used))


def _single_fans(successor: np.ndarray, start: np.ndarray, count: np.ndarray) -> bool:
    """Whether the cycle of ``successor`` through each ``start`` has exactly ``count`` elements.

    ``count`` is the number of corners at the vertex of ``start``, so a shorter cycle means
    that the vertex has more than one fan. All walks run at once, ``sum(count)`` steps in all.
    """
    corner, steps = start, 0
    while len(corner):
        corner = successor[corner]
        steps += 1
        if np.any((corner == start) & (steps < count)):
            return False
        going = count > steps + 1
        corner, start, count = corner[going], start[going], count[going]
    return True


def _count_cycles(successor: np.ndarray, longest: int) -> int:
    """Number of cycles of a permutation whose cycles have at most ``longest`` elements."""
    cycle_min = np.arange(len(successor), dtype=successor.dtype)
    step = successor
    rounds = max(1, (longest - 1).bit_length())
    # After k rounds every element holds the smallest element within 2^k steps: its whole cycle.
    for round_ in range(rounds):
        np.minimum(cycle_min, np.take(cycle_min, step), out=cycle_min)
        if round_ + 1 < rounds:
            step = np.take(step, step)
    return int(np.count_nonzero(cycle_min == np.arange(len(successor), dtype=successor.dtype)))
