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
3. *Net crossings*. Triangles met at the same distance (within ``tolerance``) are one
   point; each triangle crossed there counts +1 where the ray leaves the surface (along the
   normal) and -1 where it enters it. A point whose counts add to 0 is a touch (in and out
   again at once, or out and in), which has no length and is passed over, unless the point
   lies on the border of an open surface, where a ray in general position may pass either
   side: the surface includes its border, so that is a hit, as in Embree's test. The first
   point with a non-zero sum (or on the border) is the first hit, reported with a triangle
   of that sign.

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


def first_crossings(vertices, faces, starts, directions, rays, candidates, limit, tolerance, border_edges=None):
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
    border_edges : (m, 3) bool ndarray, optional
        Whether each face's edges AB, BC, CA lie on the surface's border (have no
        neighbour). A ray meeting the surface exactly on its border is a hit there (the
        surface includes its border) rather than a touch. Default: no border.

    Returns
    -------
    face : (k,) int ndarray
        A triangle of the first point crossed (net count not 0) or met on the border, -1
        if none. Of a crossed point's triangles it is the nearest one crossed whose sign is
        the net count's (entering for -1, leaving for +1), the lowest index on a tie; of a
        border point's, the nearest met.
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
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (eu * az + ev * bz + ew * cz) / determinant
    # Met: the closed triangle (its edges included) is on the ray, within the limit.
    met = (((eu >= 0) & (ev >= 0) & (ew >= 0)) | ((eu <= 0) & (ev <= 0) & (ew <= 0)))
    met &= (determinant != 0) & (t >= 0) & (t <= limit[rays])
    crossed &= met
    # In the ray frame a triangle whose normal points along the ray has negative edge values.
    leaving = np.where(determinant < 0, 1, -1)
    if border_edges is None:
        on_border = np.zeros(len(rays), dtype=bool)
    else:
        border = np.asarray(border_edges, dtype=bool)[candidates]  # edges AB, BC, CA
        on_border = ((eu == 0) & border[:, 1]) | ((ev == 0) & border[:, 2]) | ((ew == 0) & border[:, 0])

    keep = np.flatnonzero(met)
    if len(keep) == 0:
        return face_out, distance_out
    keep = keep[np.lexsort((candidates[keep], t[keep], rays[keep]))]
    rays, candidates, t = rays[keep], candidates[keep], t[keep]
    leaving, crossed, on_border = leaving[keep], crossed[keep], on_border[keep]
    # Points: runs of one ray's triangles each within tolerance of the previous one.
    new_point = np.r_[True, (rays[1:] != rays[:-1]) | (np.diff(t) > tolerance)]
    point = np.cumsum(new_point) - 1
    net = np.bincount(point, weights=leaving * crossed)[point]
    at_border = np.bincount(point, weights=on_border)[point] > 0
    # A point is crossed where the net count is not 0 (by a triangle of its sign), or met
    # where it lies on the surface's border (by any triangle there); otherwise passed over.
    eligible = np.where(net != 0, crossed & (leaving == np.sign(net)), at_border)
    rows = np.flatnonzero(eligible)
    if len(rows) == 0:
        return face_out, distance_out
    # Rows are sorted by ray, then distance: the first eligible row of each ray.
    firsts = rows[np.r_[True, rays[rows][1:] != rays[rows][:-1]]]
    face_out[rays[firsts]] = candidates[firsts]
    distance_out[rays[firsts]] = t[firsts]
    return face_out, distance_out
