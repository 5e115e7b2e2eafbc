"""Watertight first crossings of rays with a few candidate triangles each (Woop et al. 2013).

A ray through a vertex or along an edge shared by several triangles touches all of them at
the same distance. A tracer whose ray-triangle test is not watertight (libigl's) can miss
every one of them, and any tracer returns one of them arbitrarily, although the faces there
may both enter and leave the surface: a ray along the bone normal from a rim vertex, where
the cartilage ends on the bone, touches the solid's bottom (entering) and its wall
(leaving) at that vertex without ever going inside.

This module answers such rays exactly, on the candidate triangles around the hits a tracer
found:

1. *Watertight test* (Woop, Benthin and Wald 2013). Each triangle is moved into the ray's
   frame (origin at 0, the ray along the dominant axis, a shear), where its three edge
   functions are 2D cross products of vertex positions. A vertex's position is computed
   the same way for every triangle using it, and a shared edge's function is, bit for bit,
   the negative of the neighbour's, so a ray can never slip between two triangles.
2. *Simulation of simplicity* (Edelsbrunner and Muecke 1990). An edge function that is
   exactly 0 (the ray passes through the edge) takes the sign it has when the ray is moved
   by (e, e^2) in the sheared plane, e -> 0, which is a first-order formula in the edge's
   own coordinates. Every triangle is then either crossed or not, as by a ray in general
   position: of two triangles sharing the edge exactly one is crossed, and around a vertex
   the crossed ones are those of a generic ray next to it.
3. *Net crossings*. Triangles crossed at the same distance (within ``tolerance``) are one
   crossing point; each counts +1 where the ray leaves the surface (along the normal) and
   -1 where it enters it. A point whose counts add to 0 is a touch (in and out again at
   once, or out and in), which has no length and is passed over; the first point with a
   non-zero sum is the first crossing, reported with a triangle of that sign.

References
----------
Woop, S., Benthin, C., Wald, I. (2013). Watertight ray/triangle intersection. Journal of
Computer Graphics Techniques 2(1), 65-82.
Edelsbrunner, H., Muecke, E. P. (1990). Simulation of simplicity. ACM Transactions on
Graphics 9(1), 66-104.
"""

from __future__ import annotations

import numpy as np


def _sos_sign(value, first, second):
    """Sign of ``value - e*first + e^2*second`` as e -> 0 (0 only if all three are 0)."""
    return np.where(value != 0, np.sign(value), np.where(first != 0, -np.sign(first), np.sign(second)))


def first_crossings(vertices, faces, starts, directions, rays, candidates, limit, tolerance):
    """First net crossing of each ray with its candidate triangles, watertight.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    starts, directions : (k, 3) float ndarray
        Ray origins and unit directions.
    rays, candidates : (p,) int ndarray
        Pairs (ray, triangle) to test: the candidate triangles of each ray.
    limit : float or (k,) float ndarray
        Crossings farther than this along a ray are ignored.
    tolerance : float
        Crossings of one ray closer together than this are one crossing point.

    Returns
    -------
    face : (k,) int ndarray
        A triangle of the first crossing point whose net count is not 0, -1 if none.
        Of that point's triangles it is the nearest one whose sign is the net count's
        (entering for -1, leaving for +1), the lowest index on a tie.
    distance : (k,) float ndarray
        Distance to it along the ray (inf if none).

    Examples
    --------
    A roof of four triangles with its ridge along y at x = 0, z = 1 (normals up). A ray along x
    through the ridge touches both slopes (it enters the left one and leaves the right one at
    once): no crossing. A ray down onto the ridge enters the roof there, one up leaves it:

    >>> v = np.array([[-1., -1, 0], [-1, 1, 0], [0, -1, 1], [0, 1, 1], [1, -1, 0], [1, 1, 0]])
    >>> f = np.array([[0, 2, 3], [0, 3, 1], [2, 4, 5], [2, 5, 3]])
    >>> starts = np.array([[-2., 0, 1], [0, 0, 2], [0, 0, 0]])
    >>> directions = np.array([[1., 0, 0], [0, 0, -1], [0, 0, 1]])
    >>> face, distance = first_crossings(v, f, starts, directions, np.repeat([0, 1, 2], 4),
    ...                                  np.tile(np.arange(4), 3), np.inf, 1e-9)
    >>> face.tolist(), distance.tolist()
    ([-1, 3, 3], [inf, 1.0, 1.0])
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    starts = np.asarray(starts, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    rays = np.asarray(rays, dtype=np.int64)
    candidates = np.asarray(candidates, dtype=np.int64)
    k = len(starts)
    limit = np.broadcast_to(np.asarray(limit, dtype=np.float64), (k,))
    face_out = np.full(k, -1, dtype=np.int64)
    distance_out = np.full(k, np.inf)
    if len(rays) == 0:
        return face_out, distance_out

    # The ray frame (Woop et al. 2013, section 3): kz the dominant axis of the direction,
    # kx, ky the others, swapped when d[kz] < 0 so that the winding is kept.
    d = directions[rays]
    kz = np.argmax(np.abs(d), axis=1)
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    dz = np.take_along_axis(d, kz[:, None], 1)[:, 0]
    flip = dz < 0
    kx, ky = np.where(flip, ky, kx), np.where(flip, kx, ky)
    dx = np.take_along_axis(d, kx[:, None], 1)[:, 0]
    dy = np.take_along_axis(d, ky[:, None], 1)[:, 0]
    shear_x, shear_y, shear_z = dx / dz, dy / dz, 1.0 / dz

    def sheared(corner):
        p = vertices[faces[candidates, corner]] - starts[rays]
        pz = np.take_along_axis(p, kz[:, None], 1)[:, 0]
        px = np.take_along_axis(p, kx[:, None], 1)[:, 0] - shear_x * pz
        py = np.take_along_axis(p, ky[:, None], 1)[:, 0] - shear_y * pz
        return px, py, shear_z * pz

    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (sheared(i) for i in range(3))

    def edge(px, py, qx, qy):
        # 2D cross product p x q, and its first- and second-order terms when the ray moves by
        # (e, e^2): (p - s) x (q - s) = p x q - e (qy - py) + e^2 (qx - px), exactly.
        return _sos_sign(px * qy - py * qx, qy - py, qx - px)

    u = edge(cx, cy, bx, by)
    v = edge(ax, ay, cx, cy)
    w = edge(bx, by, ax, ay)
    crossed = (u != 0) & (u == v) & (v == w)
    # Raw edge values for the determinant and the distance (the signs above decide the hit).
    eu, ev, ew = cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax
    determinant = eu + ev + ew
    crossed &= determinant != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (eu * az + ev * bz + ew * cz) / determinant
    crossed &= (t >= 0) & (t <= limit[rays])
    # In the ray frame a triangle whose normal points along the ray has negative edge values.
    leaving = np.where(u < 0, 1, -1)

    rays, candidates, t, leaving = rays[crossed], candidates[crossed], t[crossed], leaving[crossed]
    if len(rays) == 0:
        return face_out, distance_out
    order = np.lexsort((candidates, t, rays))
    rays, candidates, t, leaving = rays[order], candidates[order], t[order], leaving[order]
    # Crossing points: runs of one ray's crossings each within tolerance of the previous.
    new_point = np.r_[True, (rays[1:] != rays[:-1]) | (np.diff(t) > tolerance)]
    point = np.cumsum(new_point) - 1
    net = np.bincount(point, weights=leaving)
    # The first triangle of each point whose sign is the net count's; points with net 0 drop out.
    agrees = np.sign(net[point]) == leaving
    first_of_point = np.full(len(net), -1, dtype=np.int64)
    rows = np.flatnonzero(agrees)
    first_of_point[point[rows[::-1]]] = rows[::-1]  # reversed so that the first row wins
    decided = np.flatnonzero(first_of_point >= 0)
    pick = first_of_point[decided]
    # The first decided point of each ray.
    ray_of = rays[pick]
    firsts = np.r_[True, ray_of[1:] != ray_of[:-1]]
    face_out[ray_of[firsts]] = candidates[pick[firsts]]
    distance_out[ray_of[firsts]] = t[pick[firsts]]
    return face_out, distance_out
