"""Exact gaps inside the triangles of A where the linear interpolation of its corners' gaps is not enough.

Why
---
:func:`~cartpipe.geometry.contact.region.contact_region` cuts every triangle of A along the
iso-lines of the gap interpolated linearly from its corners. The gap inside a triangle is
not linear: A's triangle is a chord of the curved surface and B is faceted too, so the
exact gap at the centroid differs from the mean of the corners' by about the chord sag,
``L^2 / (8 R)`` for edges ``L`` on a surface of radius ``R``. Where that sag is comparable
to ``eps1`` the area depends on the triangulation: two coincident hip surfaces (libhip m3
without gap, 0.4-1.4 mm edges) gave 687.9 mm^2 on their own meshes, 411.8 mm^2 on A split
once into 4 and 362.9 mm^2 split twice, with the same geometry.

The rule
--------
A triangle whose gap range, widened by the chord sags of A and of B there
(:func:`cartpipe.geometry.chord_sag.chord_sag`: twice the circle's ``L theta / 8`` for the
longest edge ``L`` and the largest angle ``theta`` between the corners' normals), reaches
``eps1``, ``-eps2`` or 0 (where the overlap starts: its depth and mean) is a candidate.
Its exact gap at the centroid is measured (:func:`signed_gap` along the face normal); where it
differs from the mean of the corners' by more than :data:`REFINE_SHARE` of ``eps1``, or of the
spread of its corners' gaps where that is smaller (:func:`_split_tolerance`: between nearly
parallel surfaces an error far below ``eps1`` moves the iso-line across the whole triangle),
and the difference can move the triangle across a threshold, the triangle is split into four at its
edge midpoints, whose exact gaps are measured, and the same test is applied to the four, up
to :data:`MAX_LEVELS` times (256 sub-triangles). The sub-triangles are then clipped like
whole ones. A triangle with a sample past B's border stays whole (its cut along the border
is :func:`~cartpipe.geometry.contact.surface.across_border`'s). Where the gaps are linear
enough (separated or well-resolved surfaces) nothing is split. On those hip surfaces the area
becomes 352.9 mm^2, and 352.6 and 352.4 mm^2 on A split once and twice; measured on B
(``both: true``) 348.2 mm^2, where the linear gaps gave 60.8. The same hip with its gap
(0.057 mm at the closest) at ``eps1`` 0.2 mm: with a tolerance of 3 % of ``eps1`` alone,
379.7, 377.4 and 374.4 mm^2 on A split 0, 1 and 2 times, 363.2 on B; with the spread's,
372.0, 372.1 and 371.9, and 373.5 on B (an independent check with 100 exact signed
distances per triangle of A: 371.5, and 375.4 on B).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.contact.surface import OpposingSurface, signed_gap

#: A triangle is split where the exact centroid gap differs from its corners' mean by more than this share of eps1.
REFINE_SHARE = 0.03
#: The smallest split tolerance, as a share of REFINE_SHARE * eps1 (triangles whose corners' gaps are nearly equal).
MIN_RANGE_SHARE = 0.05
#: Splits per triangle at most: 4**4 = 256 sub-triangles.
MAX_LEVELS = 4
#: Sub-triangles made in one level at most (~0.1 GB of corners and gaps): past it the level is not split.
MAX_SUB_TRIANGLES = 1_000_000


def _split_tolerance(corner_gap, tolerance):
    """Largest centroid error each triangle may keep: ``tolerance``, or less where its corners' gaps span less.

    An error ``e`` moves the threshold's iso-line across a triangle by about ``e / range`` of
    its width, where ``range`` is the spread of its corners' gaps: between nearly parallel
    surfaces the range is small and an error far below ``eps1`` still misplaces a large share
    of the triangle. :data:`REFINE_SHARE` of the range bounds that share; the floor
    (:data:`MIN_RANGE_SHARE` of ``tolerance``) keeps triangles whose gap is flat to
    rounding from being split to the last level.
    """
    spread = corner_gap.max(axis=1) - corner_gap.min(axis=1)
    return np.clip(REFINE_SHARE * spread, MIN_RANGE_SHARE * tolerance, tolerance)


def _crosses(low, high, eps1, eps2):
    """Gap ranges that reach a threshold of the region (eps1, -eps2) or 0, where the overlap starts."""
    return (((low < eps1) & (high > eps1)) | ((low < -eps2) & (high > -eps2))
            | ((low < 0.0) & (high > 0.0) & (eps2 > 0)))


@dataclass(frozen=True)
class SubTriangles:
    """Triangles of A split where their gap is not linear (:func:`split_where_not_linear`).

    Attributes
    ----------
    parent : (k,) int ndarray
        The face of A each sub-triangle lies in.
    corners : (k, 3, 3) float ndarray
        Their corners.
    gap : (k, 3) float ndarray
        The exact signed gap at their corners.
    split_faces : (s,) int ndarray
        The faces of A replaced by their sub-triangles.
    capped : bool
        A level was left unsplit for :data:`MAX_SUB_TRIANGLES`: some triangles keep a gap that
        is not linear enough.
    """

    parent: np.ndarray
    corners: np.ndarray
    gap: np.ndarray
    split_faces: np.ndarray
    capped: bool = False


def split_where_not_linear(vertices, faces, gap, face_normals, surface_b: OpposingSurface, candidates, reach, *,
                           eps1, eps2, signed=None) -> SubTriangles:
    """Split the candidate faces of A whose exact gap departs from the linear one (the rule above).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Surface A.
    gap : (n,) float ndarray
        Exact signed gap at A's vertices.
    face_normals : callable
        ``face_normals(face_ids)``: unit normals of those faces of A (outward: towards B where they
        face), asked for the faces near a threshold only.
    surface_b : OpposingSurface
    candidates : (c,) int ndarray
        Faces that may be split (in contact's reach, no corner past B's border).
    reach : (c,) float ndarray
        How far the exact gap may depart from the linear one in each candidate (the chord
        sags of A and B there, :func:`cartpipe.geometry.chord_sag.chord_sag`).
    eps1, eps2 : float
    signed : callable, optional
        ``signed(points, normals) -> (gap, past_border)``: the signed gap rule of the caller
        (default :func:`signed_gap`'s).

    Returns
    -------
    SubTriangles
    """
    if signed is None:
        def signed(points, normals):
            found = signed_gap(points, normals, surface_b)
            return found.gap, found.past_border
    tolerance = REFINE_SHARE * (eps1 if eps1 > 0 else eps2)
    candidates = np.asarray(candidates, dtype=np.int64)
    gap = np.asarray(gap, dtype=np.float64)
    # The gap ranges corner by corner (1-D gathers); the corners only of the faces near a threshold.
    columns = [gap[faces[candidates, k]] for k in range(3)]
    reach = np.asarray(reach, dtype=np.float64) + tolerance
    low = np.minimum(np.minimum(columns[0], columns[1]), columns[2]) - reach
    high = np.maximum(np.maximum(columns[0], columns[1]), columns[2]) + reach
    near = _crosses(low, high, eps1, eps2)
    parent = candidates[near]
    corners = np.asarray(vertices, dtype=np.float64)[faces[parent]]
    corner_gap = gap[faces[parent]]
    normal = np.asarray(face_normals(parent), dtype=np.float64)
    unsplittable = np.zeros(0, dtype=np.int64)
    kept_parent, kept_corners, kept_gap = [], [], []
    capped = False
    for level in range(MAX_LEVELS + 1):
        if not len(parent):
            break
        centre_gap, centre_past = signed(corners.mean(axis=1), normal)
        error = centre_gap - corner_gap.mean(axis=1)
        low = np.minimum(corner_gap.min(axis=1), centre_gap) - np.abs(error)
        high = np.maximum(corner_gap.max(axis=1), centre_gap) + np.abs(error)
        crosses = _crosses(low, high, eps1, eps2)
        split = (np.abs(error) > _split_tolerance(corner_gap, tolerance)) & crosses & (level < MAX_LEVELS)
        if 4 * int(split.sum()) > MAX_SUB_TRIANGLES:  # memory: keep this level's triangles as they are
            split[:] = False
            capped = True
        unsplittable = np.concatenate([unsplittable, parent[centre_past]])
        if level == 0:
            # Faces that need no split at the first look stay whole faces of A: nothing changes for them.
            done = ~split
            parent, corners, corner_gap, normal = parent[~done], corners[~done], corner_gap[~done], normal[~done]
            split = split[~done]
        kept_parent.append(parent[~split])
        kept_corners.append(corners[~split])
        kept_gap.append(corner_gap[~split])
        parent, corners, corner_gap, normal = parent[split], corners[split], corner_gap[split], normal[split]
        if not len(parent):
            break
        # Edge midpoints 01, 12, 20 and their exact gaps; the four children of each triangle.
        middle = 0.5 * (corners + corners[:, [1, 2, 0]])
        middle_gap, middle_past = signed(middle.reshape(-1, 3), np.repeat(normal, 3, axis=0))
        middle_gap, middle_past = middle_gap.reshape(-1, 3), middle_past.reshape(-1, 3)
        unsplittable = np.concatenate([unsplittable, parent[middle_past.any(axis=1)]])
        points = np.concatenate([corners, middle], axis=1)  # 0, 1, 2, m01, m12, m20
        values = np.concatenate([corner_gap, middle_gap], axis=1)
        children = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])
        corners = points[:, children].reshape(-1, 3, 3)
        corner_gap = values[:, children].reshape(-1, 3)
        parent, normal = np.repeat(parent, 4), np.repeat(normal, 4, axis=0)
    if not kept_parent:
        return SubTriangles(np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0, np.int64),
                            capped)
    parent, corners, corner_gap = (np.concatenate(kept_parent), np.concatenate(kept_corners),
                                   np.concatenate(kept_gap))
    # A sample past B's border: the whole face keeps its corners' clipping (and the border cut).
    keep = ~np.isin(parent, unsplittable)
    parent, corners, corner_gap = parent[keep], corners[keep], corner_gap[keep]
    return SubTriangles(parent, corners, corner_gap, np.unique(parent), capped)
