"""Thickness as the distance to the nearest point of the other surface (pyKNEEr and most MRI tools)."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.closest_point import TriangleMeshIndex


def nearest_thickness(points, target_vertices, target_faces, *, max_distance=10.0):
    """Distance from every point to the nearest point of a target surface (NaN beyond the limit).

    Never longer than the thickness along a ray from the same point.

    Parameters
    ----------
    points : (n, 3) float ndarray
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
    max_distance : float

    Returns
    -------
    distance : (n,) float ndarray
    closest_face : (n,) int ndarray
        -1 where the distance exceeds ``max_distance``.

    Examples
    --------
    >>> v = np.array([[0., 0, 1], [10, 0, 1], [0, 10, 1]]); f = np.array([[0, 1, 2]])
    >>> d, face = nearest_thickness(np.array([[1., 1, 0], [1, 1, 30]]), v, f)
    >>> d.tolist(), face.tolist()
    ([1.0, nan], [0, -1])
    """
    found = TriangleMeshIndex(target_vertices, target_faces).exact(np.asarray(points, dtype=np.float64),
                                                                with_nearest_vertex=False)
    distance = np.array(found.distance, dtype=np.float64)
    closest_face = np.array(found.face, dtype=np.int64)
    far = ~(distance <= max_distance)
    distance[far] = np.nan
    closest_face[far] = -1
    return distance, closest_face
