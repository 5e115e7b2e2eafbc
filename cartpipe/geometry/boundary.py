"""Boundary loops of triangle meshes, ordered along the face winding (vectorized).

Shared by the kernels that work on mesh borders: trimming (Grabner 3.5),
stitching (3.6) and hole filling (3.2). Everything here is array code: the only
Python loops run over pointer-jumping rounds (``log2`` of the boundary length)
or over the steps of a walk around a vertex fan (bounded by the vertex valence).
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.topology import _read_only, directed_edges, edge_table


def boundary_loops(faces: np.ndarray, edge_of: np.ndarray | None = None) -> list:
    """Closed boundary loops of a consistently oriented triangle mesh.

    A boundary edge is an edge used by exactly one face. Each loop lists its
    vertices in the order the boundary edges are traversed by their faces, so
    ``(loop[i], loop[i + 1])`` (and ``(loop[-1], loop[0])``) is an edge of a face:
    seen from the side the normals point to, the outer border of a disk runs
    counter-clockwise and a hole runs clockwise.

    Where the border touches itself at a vertex (two fans of faces meeting at one
    boundary vertex), the incoming and outgoing edges are paired by walking
    around the vertex through its faces, so each loop follows one side of the
    pinch and a pinched vertex appears more than once in the result.

    Parameters
    ----------
    faces : (m, 3) int ndarray
        Consistently oriented; edges shared by more than two faces are not allowed
        at pinched boundary vertices.
    edge_of : (3m,) int ndarray, optional
        ``edge_table(faces)[0]``, when already at hand.

    Returns
    -------
    list of (k,) int ndarray
        One array of vertex indices per loop. Each loop starts at its smallest vertex
        index (at a pinched vertex: where its first boundary edge leaves it) and loops are
        sorted by that index. Empty for a closed mesh.

    Raises
    ------
    ValueError
        When the boundary edges do not chain into closed loops (inconsistent
        winding or non-manifold edges at the border).

    Examples
    --------
    >>> square = np.array([[0, 1, 2], [0, 2, 3]])
    >>> [loop.tolist() for loop in boundary_loops(square)]
    [[0, 1, 2, 3]]
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return []
    directed = directed_edges(faces)
    if edge_of is None:
        edge_of, _ = edge_table(faces)
    boundary_rows = np.flatnonzero(np.bincount(edge_of)[edge_of] == 1)
    if len(boundary_rows) == 0:
        return []
    tail = directed[boundary_rows, 0]
    head = directed[boundary_rows, 1]

    by_tail = np.argsort(tail, kind="stable")
    first = np.searchsorted(tail[by_tail], head, side="left")
    n_leaving = np.searchsorted(tail[by_tail], head, side="right") - first
    if np.any(n_leaving == 0):
        raise ValueError("boundary edges do not form closed loops: the mesh winding is inconsistent")
    successor = by_tail[np.minimum(first, len(tail) - 1)]
    pinched = np.flatnonzero(n_leaving > 1)
    if len(pinched):
        successor[pinched] = _successor_around_fan(faces, directed, boundary_rows, pinched)
    if np.any(np.bincount(successor, minlength=len(successor)) != 1):
        raise ValueError("boundary edges do not form closed loops: a border vertex is non-manifold")

    # Rank boundary edges by (tail vertex, edge): a cycle's minimum rank is its start.
    rank = np.empty(len(tail), dtype=np.int64)
    rank[np.lexsort((np.arange(len(tail)), tail))] = np.arange(len(tail))
    leader, position = _cycle_positions(successor, rank)
    order = np.lexsort((position, leader))
    starts = np.flatnonzero(np.r_[True, leader[order][1:] != leader[order][:-1]])
    return np.split(tail[order], starts[1:])


def _successor_around_fan(faces, directed, boundary_rows, pinched):
    """Next boundary edge for boundary edges ending at a pinched vertex, by walking its fan.

    Boundary edge ``a -> v`` lies in face ``f``; the edge leaving ``v`` in ``f`` is
    either on the boundary (the answer) or shared with one neighbour face, where
    the walk continues with that face's edge leaving ``v``.
    """
    n_faces = len(faces)
    n_vertices = int(faces.max()) + 1
    row_keys = directed[:, 0] * n_vertices + directed[:, 1]
    key_order = np.argsort(row_keys)
    sorted_keys = row_keys[key_order]
    boundary_index = np.full(len(directed), -1, dtype=np.int64)
    boundary_index[boundary_rows] = np.arange(len(boundary_rows))

    rows = boundary_rows[pinched]
    answer = np.full(len(pinched), -1, dtype=np.int64)
    active = np.arange(len(pinched))
    # A walk never visits more faces than the vertex has; the valence bounds the loop.
    for _ in range(int(np.bincount(faces.ravel()).max()) + 1):
        face, corner = rows % n_faces, rows // n_faces
        leaving = ((corner + 1) % 3) * n_faces + face
        found = boundary_index[leaving] >= 0
        answer[active[found]] = boundary_index[leaving[found]]
        active, leaving = active[~found], leaving[~found]
        if len(active) == 0:
            return answer
        twin_keys = directed[leaving, 1] * n_vertices + directed[leaving, 0]
        slot = np.minimum(np.searchsorted(sorted_keys, twin_keys), len(sorted_keys) - 1)
        if np.any(sorted_keys[slot] != twin_keys):
            raise ValueError("boundary edges do not form closed loops: the mesh winding is inconsistent")
        rows = key_order[slot]
    raise ValueError("boundary edges do not form closed loops: a border vertex is non-manifold")


def _cycle_positions(successor, key):
    """For a permutation made of cycles: each element's cycle key (the smallest ``key`` in its
    cycle) and its position counted from that element along ``successor``.

    Pointer jumping: ``ceil(log2(longest cycle))`` vectorized rounds each.
    """
    n = len(successor)
    identity = np.arange(n)
    leader = np.asarray(key).copy()
    jump = successor.copy()
    while True:
        # After round k, leader[i] is the minimum key over the 2**k elements starting at i;
        # when a round changes nothing, windows tiling each cycle agree on its minimum.
        new_leader = np.minimum(leader, leader[jump])
        jump = jump[jump]
        if np.array_equal(new_leader, leader):
            break
        leader = new_leader

    # List ranking on the cycles cut open just before their leader.
    is_leader = leader == key
    link = np.where(is_leader[successor], identity, successor)
    steps_to_end = (link != identity).astype(np.int64)
    while np.any(link[link] != link):
        steps_to_end = steps_to_end + steps_to_end[link]
        link = link[link]
    _, cycle, cycle_length = np.unique(leader, return_inverse=True, return_counts=True)
    return leader, cycle_length[cycle.ravel()] - 1 - steps_to_end


def pinched_vertices(faces: np.ndarray) -> np.ndarray:
    """Border vertices where the border touches itself (more than one border edge leaves them).

    Parameters
    ----------
    faces : (m, 3) int ndarray

    Returns
    -------
    (k,) int ndarray
        Sorted vertex indices.

    Examples
    --------
    >>> pinched_vertices(np.array([[0, 1, 2], [0, 3, 4]])).tolist()
    [0]
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    edge_of, _ = edge_table(faces)
    return _pinched(faces, edge_of, np.bincount(edge_of), np.ones(len(faces), dtype=bool))


def _pinched(faces, edge_of, edge_use, alive):
    """Pinched vertices of the alive faces, from per-edge use counts of those faces."""
    rows = np.flatnonzero((edge_use[edge_of] == 1) & np.tile(alive, 3))
    tails = directed_edges(faces)[rows, 0]
    vertex, leaving = np.unique(tails, return_counts=True)
    return vertex[leaving > 1]


def unpinched_faces(faces: np.ndarray, keep: np.ndarray | None = None,
                    edge_of: np.ndarray | None = None) -> np.ndarray:
    """Faces to keep so that no border vertex is pinched: at each pinched vertex, only its
    largest fan of faces stays (repeated until no pinch is left).

    A fan is a maximal set of faces around a vertex connected through edges at that
    vertex; a pinched vertex has several. The smaller fans are typically single
    triangles or short spikes hanging on by one vertex after trimming.

    Parameters
    ----------
    faces : (m, 3) int ndarray
    keep : (m,) bool ndarray, optional
        Only these faces make up the mesh (default: all).
    edge_of : (3m,) int ndarray, optional
        ``edge_table(faces)[0]``, when already at hand.

    Returns
    -------
    (m,) bool ndarray
        A subset of ``keep``.

    Examples
    --------
    >>> unpinched_faces(np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5]])).tolist()
    [True, True, False]
    """
    from scipy.sparse import bmat, coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    keep = np.ones(len(faces), dtype=bool) if keep is None else np.array(keep, dtype=bool)
    if len(faces) == 0:
        return keep
    if edge_of is None:
        edge_of, _ = edge_table(faces)
    face_edges = edge_of.reshape(3, len(faces)).T
    edge_use = np.bincount(edge_of[np.tile(keep, 3)], minlength=int(edge_of.max()) + 1)
    while True:
        pinched = _pinched(faces, edge_of, edge_use, keep)
        if len(pinched) == 0:
            return keep
        # Incidences (pinched vertex, alive face), with the face's two edges at the vertex.
        face_row, corner = np.nonzero(np.isin(faces, pinched) & keep[:, None])
        vertex = faces[face_row, corner]
        edges_at = np.c_[face_edges[face_row, corner], face_edges[face_row, (corner + 2) % 3]]
        # Fans: incidences of one vertex linked through shared (vertex, edge) nodes.
        _, node = np.unique(np.c_[np.repeat(vertex, 2), edges_at.ravel()], axis=0, return_inverse=True)
        n_incidences = len(face_row)
        graph = coo_matrix((np.ones(2 * n_incidences, dtype=np.int8),
                            (np.repeat(np.arange(n_incidences), 2), node.ravel())),
                           shape=(n_incidences, int(node.max()) + 1))
        _, fan = connected_components(bmat([[None, graph], [graph.T, None]]), directed=False)
        fan = fan[:n_incidences]
        fan_size = np.bincount(fan)
        # Per vertex, the fan with most faces (first on a tie) stays.
        order = np.lexsort((-fan_size[fan], vertex))
        first_of_vertex = order[np.r_[True, vertex[order][1:] != vertex[order][:-1]]]
        kept_fans = np.zeros(len(fan_size), dtype=bool)
        kept_fans[fan[first_of_vertex]] = True
        dropped = np.unique(face_row[~kept_fans[fan]])
        keep[dropped] = False
        edge_use -= np.bincount(face_edges[dropped].ravel(), minlength=len(edge_use))


def edge_connected_face_labels(faces: np.ndarray, edge_of: np.ndarray | None = None) -> np.ndarray:
    """Component label of every face, faces being connected when they share an edge.

    Unlike vertex connectivity, two pieces touching at a single vertex are apart. One face
    on every edge stands for it, and each face is linked to the faces standing for its
    three edges: the faces sharing an edge end up in one component, with no sort.

    Parameters
    ----------
    faces : (m, 3) int ndarray
    edge_of : (3m,) int ndarray, optional
        ``edge_table(faces)[0]``, when already at hand.

    Returns
    -------
    (m,) int ndarray
        Labels 0..k-1 (read-only), numbered in the order of each component's first face.

    Examples
    --------
    >>> edge_connected_face_labels(np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5]])).tolist()
    [0, 0, 1]
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    n_faces = len(faces)
    if edge_of is None:
        edge_of, _ = edge_table(faces)
    if n_faces == 0:
        return _read_only(np.zeros(0, dtype=np.int32))
    index = np.int32 if 3 * n_faces < np.iinfo(np.int32).max else np.int64  # csgraph works in int32
    standing_for = np.empty(int(edge_of.max()) + 1, dtype=index)
    standing_for[edge_of] = np.tile(np.arange(n_faces, dtype=index), 3)  # any face on the edge will do
    neighbour = standing_for[edge_of].reshape(3, n_faces).T  # face-major: the rows of the graph
    linked = neighbour != np.arange(n_faces, dtype=index)[:, None]
    row_start = np.zeros(n_faces + 1, dtype=index)
    np.cumsum(np.count_nonzero(linked, axis=1), out=row_start[1:])
    # float64 weights and int32 indices are what csgraph works on: no conversion copy.
    graph = csr_matrix((np.ones(int(row_start[-1])), neighbour[linked], row_start), shape=(n_faces, n_faces))
    _, labels = connected_components(graph, directed=False)
    return _read_only(labels)


def loop_lengths(vertices: np.ndarray, loops: list) -> np.ndarray:
    """Perimeter of each closed loop.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    loops : list of (k,) int ndarray

    Returns
    -------
    (len(loops),) float ndarray

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> loop_lengths(v, [np.array([0, 1, 2, 3])]).tolist()
    [4.0]
    """
    return np.array([
        np.linalg.norm(vertices[np.roll(loop, -1)] - vertices[loop], axis=1).sum() for loop in loops
    ])
