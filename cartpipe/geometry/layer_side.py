"""Which side of the other surface a layer's surface lies on, vertex by vertex."""

from __future__ import annotations

import numpy as np


def minority_side_share(points, weights, closest_points, normals_at_closest, measured) -> float:
    """Share of a surface lying on the other side of its partner than most of it does.

    Each surface of a layer lies on one side of the other: the cartilage surface is in
    front of the bone everywhere, whichever way the files' normals point. The side of a
    point is the sign of ``(point - closest point) . normal`` of the face holding its
    closest point. Where the surfaces interpenetrate (cartilage pushed into the bone),
    part of the surface lies behind the other one: the weight of the smaller side over
    the weight of both is that part's share. Points on the other surface (distance 0)
    and points not ``measured`` (e.g. closest point on the other surface's border, where
    the side is not defined) do not count.

    Parameters
    ----------
    points : (n, 3) float ndarray
    weights : (n,) float ndarray
        E.g. vertex areas.
    closest_points : (n, 3) float ndarray
        Closest point of each point on the other surface.
    normals_at_closest : (n, 3) float ndarray
        Normal of the other surface's face holding that closest point (any length, any
        consistent orientation).
    measured : (n,) bool ndarray
        Points whose side is defined.

    Returns
    -------
    float
        In [0, 0.5]; 0 when no point counts.

    Examples
    --------
    Three points above a plane and one below it, equal weights:

    >>> p = np.array([[0., 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, -1]])
    >>> q = p * [1, 1, 0]
    >>> n = np.tile([0., 0, 1], (4, 1))
    >>> minority_side_share(p, np.ones(4), q, n, np.ones(4, bool))
    0.25
    """
    side = np.einsum("ij,ij->i", np.asarray(points) - np.asarray(closest_points), np.asarray(normals_at_closest))
    weights = np.asarray(weights, dtype=np.float64) * np.asarray(measured, dtype=bool)
    front = float(weights[side > 0].sum())
    behind = float(weights[side < 0].sum())
    total = front + behind
    return min(front, behind) / total if total > 0 else 0.0
