"""Per-vertex geometry: area-weighted vertex normals, barycentric vertex areas, the mean edge length.

Vertex normals are the plain (scale-free) ones: the mean of the adjacent faces' normals,
weighted by their areas. For normals at a declared scale (``normal_radius_mm``) see
:mod:`cartpipe.geometry.normals`. A vertex's area (a third of each adjacent face's) weights
per-vertex statistics by the surface they stand for, as thickness and precision maps need.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_areas, triangle_normals


def area_weighted_normal_sums(vertices: np.ndarray, faces: np.ndarray,
                              face_normals: np.ndarray | None = None) -> np.ndarray:
    """Sum of the adjacent faces' cross products at every vertex: the area-weighted normal, not normalised.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces`` (twice the area long),
        when the caller has them (``mesh.face_normal_vectors``).

    Returns
    -------
    (n, 3) float ndarray

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]])
    >>> area_weighted_normal_sums(v, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 2.0]
    """
    # |cross| is twice the face area, so summing raw cross products weights by area.
    face_normals = triangle_normals(vertices, faces) if face_normals is None else face_normals
    corner_vertex = faces.ravel()
    # float64 also when there are no faces (a bincount of nothing is an integer array).
    return np.stack([np.bincount(corner_vertex, weights=np.repeat(face_normals[:, axis], 3),
                                 minlength=len(vertices)) for axis in range(3)], axis=1).astype(np.float64, copy=False)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray | None = None) -> np.ndarray:
    """Unit vertex normals: the area-weighted mean of the adjacent face normals.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces``, when the caller has them.

    Returns
    -------
    (n, 3) float ndarray
        Zero rows for vertices without faces (or whose faces cancel out).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(v, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 1.0]
    """
    normals = area_weighted_normal_sums(vertices, faces, face_normals)
    length = normal_lengths(normals)[:, None]
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray, face_areas: np.ndarray | None = None) -> np.ndarray:
    """A third of the area of every face, given to each of its vertices (barycentric areas).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    face_areas : (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_areas` of ``faces``, when the caller has them
        (``mesh.face_areas``).

    Returns
    -------
    (n,) float ndarray
        Sums to the total area; 0 for vertices no face uses.

    Examples
    --------
    >>> vertex_areas(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).round(6).tolist()
    [0.166667, 0.166667, 0.166667]
    """
    face_areas = triangle_areas(vertices, faces) if face_areas is None else face_areas
    return np.bincount(faces.ravel(), weights=np.repeat(face_areas / 3.0, 3), minlength=len(vertices))


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean edge length over the three edges of every face (the paper's "average vertex distance").

    Interior edges count once per face, so they weigh twice as much as border edges:
    the same spacing estimate without finding the unique edges.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face.

    Returns
    -------
    float

    Examples
    --------
    >>> mean_edge_length(np.array([[0., 0, 0], [3, 0, 0], [0, 4, 0]]), np.array([[0, 1, 2]]))
    4.0
    """
    # Coordinate by coordinate, edge by edge of the faces (directed_edges' order): 3x faster
    # than gathering (3m, 3) rows, and the same lengths in the same order.
    x, y, z = np.asarray(vertices, dtype=np.float64).T.copy()
    corners = np.asarray(faces).T
    lengths = []
    for tail, head in ((corners[0], corners[1]), (corners[1], corners[2]), (corners[2], corners[0])):
        dx, dy, dz = x[head] - x[tail], y[head] - y[tail], z[head] - z[tail]
        lengths.append(np.sqrt(dx * dx + dy * dy + dz * dz))
    return float(np.concatenate(lengths).mean())
