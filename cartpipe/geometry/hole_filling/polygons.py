"""Planar polygons and triangle angles for hole filling: simplicity, orientation, corner angles."""

from __future__ import annotations

import numpy as np


def polygon_is_simple(polygon: np.ndarray) -> bool:
    """Whether a closed 2-D polygon has no crossing, touching or repeated edges.

    Parameters
    ----------
    polygon : (k, 2) float ndarray
        Vertices in order; the last connects back to the first.

    Returns
    -------
    bool

    Examples
    --------
    >>> polygon_is_simple(np.array([[0., 0], [1, 0], [1, 1], [0, 1]]))
    True
    >>> polygon_is_simple(np.array([[0., 0], [1, 1], [1, 0], [0, 1]]))
    False
    """
    k = len(polygon)
    if k < 3 or len(np.unique(polygon, axis=0)) < k:
        return False
    start, end = polygon, np.roll(polygon, -1, axis=0)
    index = np.arange(k)
    chunk = max(1, 2_000_000 // k)
    for first in range(0, k, chunk):
        i = index[first:first + chunk, None]
        j = index[None, :]
        # Adjacent edges share an endpoint by construction; every other pair must be disjoint.
        candidate = (j > i + 1) & ~((i == 0) & (j == k - 1))
        a, b = start[i], end[i]
        c, d = start[j], end[j]
        d1 = _orient(c, d, a)
        d2 = _orient(c, d, b)
        d3 = _orient(a, b, c)
        d4 = _orient(a, b, d)
        crossing = (d1 * d2 <= 0) & (d3 * d4 <= 0)
        # Collinear disjoint segments give all-zero orientations: keep only overlapping ones.
        collinear = (d1 == 0) & (d2 == 0)
        overlap = _interval_overlap(a, b, c, d)
        if np.any(candidate & crossing & (~collinear | overlap)):
            return False
    return True


def _orient(p, q, r):
    return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                   - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))


def _interval_overlap(a, b, c, d):
    low1, high1 = np.minimum(a, b), np.maximum(a, b)
    low2, high2 = np.minimum(c, d), np.maximum(c, d)
    return np.all((low1 <= high2) & (low2 <= high1), axis=-1)


def corner_angles(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Interior angle (radians) at each corner of each triangle, for 2-D or 3-D points.

    Returns
    -------
    (m, 3) float ndarray
        Column c is the angle at ``triangles[:, c]``.

    Examples
    --------
    >>> np.degrees(corner_angles(np.array([[0., 0], [1, 0], [0, 1]]), np.array([[0, 1, 2]]))).round(6)
    array([[90., 45., 45.]])
    """
    if points.shape[1] == 2:
        points = np.c_[points, np.zeros(len(points))]
    corners = points[triangles]
    angles = np.empty(triangles.shape)
    for c in range(3):
        u = corners[:, (c + 1) % 3] - corners[:, c]
        v = corners[:, (c + 2) % 3] - corners[:, c]
        angles[:, c] = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))
    return angles


def triangle_min_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Smallest interior angle of every triangle, in degrees.

    Examples
    --------
    >>> triangle_min_angles(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).round(6)
    array([45.])
    """
    return np.degrees(corner_angles(vertices, faces).min(axis=1))


def border_problem(polygon):
    """Why a 2-D image of a hole border cannot be triangulated ('' if it can)."""
    if not polygon_is_simple(polygon):
        return "not a simple polygon"
    # The hole lies right of the loop direction, so seen from the front the loop runs clockwise.
    if signed_area(polygon) >= 0:
        return "runs the wrong way round"
    return ""


def signed_area(polygon):
    """Shoelace area of a closed 2-D polygon, positive when counter-clockwise."""
    following = np.roll(polygon, -1, axis=0)
    return 0.5 * float(np.sum(polygon[:, 0] * following[:, 1] - following[:, 0] * polygon[:, 1]))
