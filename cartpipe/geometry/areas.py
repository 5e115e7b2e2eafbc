"""Triangle normals and areas, and the vector area of a surface or of a closed loop.

The primitives every measurement is built on: the cross product of a triangle's edges
(:func:`triangle_normals`) is its normal, twice its area long, so summing it weights by
area (vertex normals, the mean orientation of a surface) and its length gives the area
(:func:`triangle_areas`, the ``area`` of Grabner et al. 2007, Section 3.7). A mesh caches
both (``Mesh.face_normal_vectors``, ``Mesh.face_areas``; ``Mesh.face_normals`` are the unit ones); compute them here only for arrays that
are not a mesh.
"""

from __future__ import annotations

import numpy as np


def triangle_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Cross product ``(b - a) x (c - a)`` of every triangle: its normal, twice its area long.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    (m, 3) float ndarray
        Right-handed with the corner order; zero for degenerate triangles.

    Examples
    --------
    >>> triangle_normals(np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 2.0]]
    """
    # Coordinate by coordinate (one gather per corner and axis, from the columns): the same
    # numbers 1.5x faster than gathering (m, 3) rows, itself 1.6x faster than np.cross.
    first, second, third = np.asarray(faces).T
    edges = []  # per axis: (b - a, c - a)
    for axis in np.asarray(vertices).T:
        start = axis[first]
        edges.append((axis[second] - start, axis[third] - start))
    normal = np.empty((len(first), 3), dtype=edges[0][0].dtype)
    for axis, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        (u_i, w_i), (u_j, w_j) = edges[i], edges[j]
        np.multiply(u_i, w_j, out=normal[:, axis])
        normal[:, axis] -= u_j * w_i
    return normal


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every triangle.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    (m,) float ndarray
        Areas in the squared unit of ``vertices``.

    Examples
    --------
    >>> triangle_areas(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    array([0.5])
    """
    return normal_lengths(triangle_normals(vertices, faces)) / 2.0


def normal_lengths(normals: np.ndarray) -> np.ndarray:
    """Euclidean length of every row of an (m, 3) array (of :func:`triangle_normals`: twice the areas).

    Parameters
    ----------
    normals : (m, 3) float ndarray

    Returns
    -------
    (m,) float ndarray

    Examples
    --------
    >>> normal_lengths(np.array([[3.0, 4.0, 0.0]]))
    array([5.])
    """
    return np.sqrt(np.einsum("ij,ij->i", normals, normals))


def vector_area(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Sum of the area-weighted face normals; for an open surface it depends only on its border.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    (3,) float ndarray
        Its direction is the surface's mean orientation; its length, the area of the
        surface projected on the plane normal to it.

    Examples
    --------
    >>> vector_area(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).tolist()
    [0.0, 0.0, 0.5]
    """
    return 0.5 * triangle_normals(vertices, faces).sum(axis=0)


def loop_vector_area(points: np.ndarray) -> np.ndarray:
    """Vector area ``1/2 sum x_i x x_(i+1)`` of a closed polygon.

    By Stokes' theorem it equals :func:`vector_area` of any surface the polygon bounds
    (wound the same way), so it gives the mean orientation of a disk from its border
    alone, without touching its faces.

    Parameters
    ----------
    points : (k, 3) float ndarray
        The polygon's corners in order; the last joins the first.

    Returns
    -------
    (3,) float ndarray

    Examples
    --------
    >>> loop_vector_area(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])).tolist()
    [0.0, 0.0, 0.5]
    """
    return 0.5 * np.cross(points, np.roll(points, -1, axis=0)).sum(axis=0)


