"""Wrong inputs a thickness map must not be computed from: the same surface twice, coincident or
unrelated surfaces, inconsistent winding. Each raises :class:`~cartpipe.geometry.input_error.InputError`
naming which input looks like which (``cartilage`` and ``bone`` are the inputs' labels)."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.components import face_components
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.topology import directed_edges

#: Above this share of coincident vertices (both ways) the two inputs are the same surface.
IDENTICAL_SHARE = 0.9
#: Below this share of the cartilage having bone under it, the bone is not the cartilage's (or the two are swapped).
SMALLEST_FOOTPRINT_SHARE = 0.1
#: Above this share of the footprint's rays hitting the cartilage behind the bone, the surfaces interpenetrate.
INTERPENETRATION_SHARE = 0.2
#: A median thickness below this (mm) means the two surfaces lie on each other.
COINCIDENT_MM = 0.01
# Odd 64-bit multipliers (from splitmix64) that spread every bit of a coordinate over the key.
_MIX = np.array([0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB], dtype=np.uint64)


def shared_vertices(points, other_points) -> np.ndarray:
    """Which points are also, bit for bit, points of ``other_points``.

    ``split_solid``'s two surfaces share their border vertices exactly, and a file given
    twice shares all of them. Each point's three coordinates are mixed into one 64-bit key;
    points whose key occurs among the other points' are then compared coordinate by
    coordinate, so a key collision never counts as a shared point. One sort of the other
    points' keys: ~0.02 s for 150k points each.

    Parameters
    ----------
    points : (n, 3) float ndarray
    other_points : (p, 3) float ndarray

    Returns
    -------
    (n,) bool ndarray

    Examples
    --------
    >>> shared_vertices(np.array([[0., 0, 0], [1, 2, 3]]), np.array([[1., 2, 3]])).tolist()
    [False, True]
    """
    bits = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3).view(np.uint64)
    other_bits = np.ascontiguousarray(other_points, dtype=np.float64).reshape(-1, 3).view(np.uint64)
    shared = np.zeros(len(bits), dtype=bool)
    if not len(bits) or not len(other_bits):
        return shared
    keys, other_keys = _keys(bits), _keys(other_bits)
    order = np.argsort(other_keys)
    sorted_keys = other_keys[order]
    first = np.searchsorted(sorted_keys, keys)
    pending = np.flatnonzero(first < len(sorted_keys))
    offset = 0
    while len(pending):
        slot = first[pending] + offset
        inside = slot < len(sorted_keys)
        pending, slot = pending[inside], slot[inside]
        same_key = sorted_keys[slot] == keys[pending]
        pending, slot = pending[same_key], slot[same_key]
        equal = (bits[pending] == other_bits[order[slot]]).all(axis=1)
        shared[pending[equal]] = True
        pending = pending[~equal]  # a collision: try the next point with the same key
        offset += 1
    return shared


def _keys(bits):
    return (bits[:, 0] * _MIX[0]) ^ (bits[:, 1] * _MIX[1]) ^ (bits[:, 2] * _MIX[2])


def refuse_identical(cartilage_vertices, bone_vertices, *, cartilage="cartilage", bone="bone"):
    """InputError when the two inputs are the same surface (the same file given twice, typically).

    They are when more than :data:`IDENTICAL_SHARE` of each one's vertices are, bit for
    bit, vertices of the other; with vertex counts more than 10 % apart that cannot be.

    Examples
    --------
    >>> v = np.random.default_rng(0).random((20, 3))
    >>> refuse_identical(v, v[::-1])
    Traceback (most recent call last):
    ...
    cartpipe.geometry.input_error.InputError: the cartilage 'cartilage' and the bone 'bone' are the same surface (100 % of the cartilage's vertices are the bone's)
    """
    n_cartilage, n_bone = len(cartilage_vertices), len(bone_vertices)
    if not (n_cartilage and n_bone) or not (0.9 < n_cartilage / n_bone < 1.1):
        return  # 90 % of each on the other is impossible with such different vertex counts
    on_bone = shared_vertices(cartilage_vertices, bone_vertices).mean()
    if on_bone > IDENTICAL_SHARE and shared_vertices(bone_vertices, cartilage_vertices).mean() > IDENTICAL_SHARE:
        raise InputError(
            f"the cartilage {cartilage!r} and the bone {bone!r} are the same surface "
            f"({100 * on_bone:.0f} % of the cartilage's vertices are the bone's)",
            hint="give the cartilage and the bone files of the same joint, not one file twice")


def refuse_coincident(values, *, cartilage="cartilage", bone="bone"):
    """InputError when the thickness is zero almost everywhere: the two surfaces coincide."""
    valid = values[np.isfinite(values)]
    if len(valid) and np.median(valid) < COINCIDENT_MM:
        raise InputError(
            f"the cartilage {cartilage!r} lies on the bone {bone!r}: the median thickness is "
            f"{np.median(valid):.2g} mm",
            hint="the two inputs are the same surface (or both the bone side): give the articular surface "
                 "as the cartilage")


def refuse_small_footprint(footprint_area, expected_area, *, cartilage="cartilage", bone="bone"):
    """InputError when the bone lies under only a sliver of the cartilage: the wrong bone, or swapped inputs."""
    if footprint_area < SMALLEST_FOOTPRINT_SHARE * expected_area:
        raise InputError(
            f"the bone {bone!r} lies under only {100 * footprint_area / expected_area:.1f} % of the cartilage "
            f"{cartilage!r} ({footprint_area:.3g} of {expected_area:.3g} mm^2): almost every ray misses",
            hint="check that `cartilage` and `bone` are not swapped and that the bone is the one this cartilage "
                 "sits on (same joint, frame and units)")


def refuse_inconsistent_winding(faces, n_vertices, *, what, edge_of=None):
    """InputError when faces walk an edge the same way (flipped winding or duplicated faces): no vertex normals.

    ``what`` names the mesh in the message (e.g. ``"bone mesh 'bone'"``); ``edge_of`` as for
    :func:`repeated_directed_edges`.
    """
    repeated = repeated_directed_edges(faces, n_vertices, edge_of)
    if repeated:
        raise InputError(f"{what} has {repeated} edges with inconsistent winding (or duplicated faces), so its "
                         "vertex normals are meaningless there",
                         hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently') first")


def repeated_directed_edges(faces: np.ndarray, n_vertices: int, edge_of: np.ndarray | None = None) -> int:
    """How many directed edges occur more than once: two faces walking an edge the same way.

    That is what flipped winding (or a duplicated face) looks like; a consistently
    wound manifold walks each interior edge once in each direction. One integer key
    per directed edge and a sort: ~0.05 s on 300k faces. With the mesh's edge table
    (``edge_of``: the undirected edge of every directed edge of
    :func:`~cartpipe.geometry.topology.directed_edges`, ``mesh.edge_table[0]``) no sort
    is needed: an edge walked ``k`` times low-to-high and ``l`` times high-to-low repeats
    ``max(k - 1, 0) + max(l - 1, 0)`` directed edges.

    Examples
    --------
    >>> faces = np.array([[0, 1, 2], [0, 1, 3]])
    >>> repeated_directed_edges(faces, 4)
    1
    >>> from cartpipe.geometry.topology import edge_table
    >>> repeated_directed_edges(faces, 4, edge_table(faces, 4)[0])
    1
    """
    directed = directed_edges(faces)
    if edge_of is not None:
        forward = directed[:, 0] < directed[:, 1]
        edge_of = np.asarray(edge_of)
        walks = np.bincount(edge_of[forward]), np.bincount(edge_of[~forward])
        return int(sum(np.maximum(count - 1, 0).sum() for count in walks))
    keys = np.sort(directed[:, 0] * np.int64(n_vertices) + directed[:, 1])
    return int(np.count_nonzero(keys[1:] == keys[:-1]))


def vertex_components(faces: np.ndarray, n_vertices: int, edges: np.ndarray | None = None) -> np.ndarray:
    """Connected-component label of every vertex (faces sharing a vertex connect; -1 for unused vertices).

    ``edges``: the mesh's undirected edges (``mesh.edge_table[1]``), when the caller has them:
    the graph of the face edges without building it again. The labels are the same either way
    (scipy numbers the components by their lowest vertex).

    Examples
    --------
    >>> faces = np.array([[0, 1, 2], [3, 4, 5]])
    >>> vertex_components(faces, 7).tolist()
    [0, 0, 0, 1, 1, 1, -1]
    >>> from cartpipe.geometry.topology import edge_table
    >>> vertex_components(faces, 7, edge_table(faces, 7)[1]).tolist()
    [0, 0, 0, 1, 1, 1, -1]
    """
    labels = np.full(n_vertices, -1, dtype=np.int64)
    if edges is None:
        labels[faces] = face_components(faces, n_vertices)[:, None]
        return labels
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = np.asarray(edges).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    vertex_label = connected_components(graph, directed=False)[1]
    labels[faces] = vertex_label[faces]
    return labels
