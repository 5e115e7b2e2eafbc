"""The normal that signs a distance to a closed triangle mesh: the angle-weighted pseudo-normal of the closest feature."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_normals

#: A barycentric coordinate below this is 0: the closest point lies on the opposite edge (or vertex).
ON_FEATURE = 1e-9


def pseudo_normals(vertices, faces, face, barycentric) -> np.ndarray:
    """Pseudo-normal at each closest point: of its face, of its edge, or angle-weighted of its vertex.

    A point's closest point on a closed, consistently wound mesh tells inside from outside by the
    sign of ``(point - closest) . n`` only with ``n`` the pseudo-normal of the feature the closest
    point lies on (Baerentzen and Aanaes 2005): the face's normal inside a face, the sum of the
    two adjacent faces' unit normals on an edge, the sum of the incident faces' unit normals
    weighted by their angles at a vertex. The closest face's own normal gives the wrong sign
    where the closest point is on a sharp edge: 27 of a hip cartilage solid's 5992 vertices,
    compared with the same solid moved by 0.5 degrees, read up to 0.16 mm with the wrong sign.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Consistently wound (a closed surface, or an open one away from its border).
    face : (k,) int ndarray
        The closest face of every point.
    barycentric : (k, 3) float ndarray
        The closest point's barycentric coordinates in its face.

    Returns
    -------
    (k, 3) float ndarray
        Unit vectors (zero where the feature has none).

    Examples
    --------
    A cube's corner seen from outside along its diagonal: the pseudo-normal points along it.

    >>> import trimesh
    >>> cube = trimesh.creation.box()
    >>> corner = int(np.argmax(cube.vertices.sum(axis=1)))
    >>> f = int(np.flatnonzero((cube.faces == corner).any(axis=1))[0])
    >>> b = (cube.faces[f] == corner).astype(float)
    >>> np.round(pseudo_normals(cube.vertices, cube.faces, np.array([f]), b[None]), 4).tolist()
    [[0.5774, 0.5774, 0.5774]]

    References
    ----------
    Baerentzen J. A., Aanaes H. (2005), Signed distance computation using the angle weighted
    pseudonormal, IEEE TVCG 11(3): 243-253.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    face = np.asarray(face, dtype=np.int64)
    barycentric = np.asarray(barycentric, dtype=np.float64)
    unit = _unit(triangle_normals(vertices, faces))
    result = unit[face].copy()
    zero = barycentric < ON_FEATURE
    on_vertex = np.flatnonzero(zero.sum(axis=1) == 2)
    on_edge = np.flatnonzero(zero.sum(axis=1) == 1)
    if len(on_vertex):
        corner = faces[face[on_vertex], np.argmax(barycentric[on_vertex], axis=1)]
        wanted = np.unique(corner)
        result[on_vertex] = _angle_weighted(vertices, faces, unit, wanted)[np.searchsorted(wanted, corner)]
    if len(on_edge):
        # The edge opposite the zero coordinate, and the other face that walks it backwards.
        opposite = np.argmax(zero[on_edge], axis=1)
        first = faces[face[on_edge], (opposite + 1) % 3]
        second = faces[face[on_edge], (opposite + 2) % 3]
        n = len(vertices)
        directed = (faces * n + np.roll(faces, -1, axis=1)).ravel()  # edge k of face f: corner k -> k + 1
        order = np.argsort(directed, kind="stable")
        key = second * n + first  # the same edge walked by the neighbour
        at = np.searchsorted(directed[order], key)
        found = (at < len(order)) & (directed[order][np.minimum(at, len(order) - 1)] == key)
        neighbour = np.where(found, order[np.minimum(at, len(order) - 1)] // 3, face[on_edge])
        result[on_edge] = unit[face[on_edge]] + np.where(found[:, None], unit[neighbour], 0.0)
    return _unit(result)


def _angle_weighted(vertices, faces, unit, wanted):
    """Angle-weighted sums of the incident faces' unit normals at the vertices ``wanted`` (sorted)."""
    incident = np.isin(faces, wanted)
    rows, corner = np.nonzero(incident)
    at = vertices[faces[rows, corner]]
    one = vertices[faces[rows, (corner + 1) % 3]] - at
    two = vertices[faces[rows, (corner + 2) % 3]] - at
    cos = np.einsum("ij,ij->i", one, two) / np.maximum(np.linalg.norm(one, axis=1) * np.linalg.norm(two, axis=1),
                                                       np.finfo(float).tiny)
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    sums = np.zeros((len(wanted), 3))
    np.add.at(sums, np.searchsorted(wanted, faces[rows, corner]), angle[:, None] * unit[rows])
    return sums


def _unit(vectors):
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)
