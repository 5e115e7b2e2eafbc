"""The contact region on A: its area (clipped along iso-lines, or by whole triangles), centroid and overlap."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.contact.clip import ConvexPolygons

METHODS = ("clip", "triangle")
# Polygon features: position (0-2), overlap depth = -gap (3), margin to B's border (4).
_DEPTH, _MARGIN = 3, 4


@dataclass(frozen=True)
class ContactRegion:
    """The contact region on A and what it measures.

    Attributes
    ----------
    face_area : (m,) float ndarray
        Contact area inside every face of A (mm^2).
    area : float
        Total contact area (mm^2).
    centroid : (3,) float ndarray
        Area-weighted centroid of the region (NaN without contact).
    mean_overlap : float
        Mean interpenetration depth ``max(0, -gap)`` over the region (NaN without contact).
    max_overlap : float
        Largest interpenetration depth inside the region (0 where it only touches; NaN without contact).
    full_faces, clipped_faces : int
        Faces counted whole, and faces cut along an iso-line (or decided whole by the
        per-triangle rule, for ``method="triangle"``).
    surface_area : float
        Area of all the faces given (masked or not), mm^2: the contact fraction's denominator.
    split_faces : int
        Faces measured by sub-triangles with exact gaps (:func:`with_sub_triangles`).
    split_capped : bool
        Some faces needed more sub-triangles than the memory bound allowed (their gap is linear).
    """

    face_area: np.ndarray
    area: float
    centroid: np.ndarray
    mean_overlap: float
    max_overlap: float
    full_faces: int
    clipped_faces: int
    surface_area: float
    split_faces: int = 0
    split_capped: bool = False


def contact_region(vertices, faces, gap, *, eps1, eps2, past=None, margin=None, method="clip",
                   face_mask=None, face_areas=None, corners_past=None) -> ContactRegion:
    """Area, centroid and overlap of the region of A where ``-eps2 < gap < eps1``, inside B's border.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Surface A.
    gap : (n,) float ndarray
        Signed gap at every vertex (finite wherever a face in ``face_mask`` uses it).
    eps1, eps2 : float
        Largest gap and largest overlap depth still in contact (mm).
    past : (n,) bool ndarray, optional
        Vertices past B's border (default none). A triangle with all corners past is out.
    margin : (n,) float ndarray, optional
        Signed margin to B's border (>= 0 inside, <= 0 past), needed (finite) only at
        the corners of triangles with some but not all corners past, where ``gap`` must
        also be continued past the border (:func:`across_border`).
    method : {"clip", "triangle"}
        ``clip``: each triangle is cut along the iso-lines ``gap = eps1``, ``gap = -eps2``,
        ``margin = 0`` of the linear interpolation, and the part in contact counts.
        ``triangle``: Grabner's per-triangle decision, a triangle counts whole when its
        gap range meets ``(-eps2, eps1)`` and not all its corners are past B's border.
    face_mask : (m,) bool ndarray, optional
        Faces that take part (default all).
    face_areas : (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_areas` of ``faces``, when the caller has them.
    corners_past : (m,) uint8 ndarray, optional
        :func:`corners_flagged` of ``past``, when the caller has it.

    Returns
    -------
    ContactRegion

    Examples
    --------
    A unit square 0.5 mm above a plane B whose gap rises to 1.5 mm along x: the region
    ``gap < 1`` is half of it.

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> region = contact_region(v, f, np.array([0.5, 1.5, 1.5, 0.5]), eps1=1.0, eps2=1.0)
    >>> round(region.area, 12), region.centroid.round(12).tolist()
    (0.5, [0.25, 0.5, 0.0])
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    faces = np.asarray(faces, dtype=np.int64)
    face_mask = np.ones(len(faces), dtype=bool) if face_mask is None else np.asarray(face_mask, dtype=bool)
    depth = -np.asarray(gap, dtype=np.float64)
    past = np.zeros(len(vertices), dtype=bool) if past is None else np.asarray(past, dtype=bool)
    area = triangle_areas(vertices, faces) if face_areas is None else np.asarray(face_areas, dtype=np.float64)
    if method == "triangle":
        return _whole_triangles(vertices, faces, depth[faces], past[faces], area, face_mask, eps1, eps2)
    face_area = np.zeros(len(faces))

    # Per corner, as 1-D arrays: reductions over the short axis of an (m, 3) array are 3x slower.
    corner_depth = [depth[faces[:, k]] for k in range(3)]
    deepest = np.maximum(np.maximum(corner_depth[0], corner_depth[1]), corner_depth[2])
    shallowest = np.minimum(np.minimum(corner_depth[0], corner_depth[1]), corner_depth[2])
    corners_past = corners_flagged(past, faces) if corners_past is None else corners_past
    inside = face_mask & (deepest < eps2) & (shallowest > -eps1) & (corners_past == 0)
    # Fully inside faces are exact as they are, unless the overlap starts inside them
    # (its integral needs the cut at gap = 0).
    full = inside & ((shallowest >= 0) | (deepest <= 0))
    # A face is out when no corner is in range; fmin/fmax skip corners without a gap (NaN).
    outside = (~face_mask | (np.fmin(np.fmin(*corner_depth[:2]), corner_depth[2]) >= eps2)
               | (np.fmax(np.fmax(*corner_depth[:2]), corner_depth[2]) <= -eps1) | (corners_past == 3))
    partial = np.flatnonzero(~full & ~outside)

    # One index array for the full faces, taken from every per-face array (not a boolean mask applied 8 times).
    full_rows = np.flatnonzero(full)
    weight = area[full_rows]
    face_area[full_rows] = weight
    full_faces = faces[full_rows]
    centroid_sum = weight @ (vertices[full_faces[:, 0]] + vertices[full_faces[:, 1]] + vertices[full_faces[:, 2]]) / 3
    overlap_sum = float(weight @ sum(np.maximum(d[full_rows], 0.0) for d in corner_depth) / 3)
    max_overlap = float(np.max(deepest[full_rows], initial=0.0))

    if len(partial):
        # Faces that the border does not cross get a constant positive margin: no cut.
        border_crossed = corners_past[partial] > 0
        corner_margin = np.ones((len(partial), 3))
        if border_crossed.any():
            if margin is None:
                raise ValueError("triangles cross B's border: their corners need a margin")
            corner_margin[border_crossed] = np.asarray(margin, dtype=np.float64)[faces[partial[border_crossed]]]
        features = np.stack([depth[faces[partial]], corner_margin], axis=2)
        polygons = ConvexPolygons.from_triangles(vertices[faces[partial]], features)
        polygons = polygons.clip(eps2 - polygons.feature(_DEPTH))
        polygons = polygons.clip(eps1 + polygons.feature(_DEPTH))
        polygons = polygons.clip(polygons.feature(_MARGIN))
        clipped_area = polygons.areas()
        face_area[partial] = clipped_area
        centroid_sum = centroid_sum + np.array([polygons.integrals(i).sum() for i in range(3)])
        overlapping = polygons.clip(polygons.feature(_DEPTH))
        overlap_sum += float(overlapping.integrals(_DEPTH).sum())
        max_overlap = max(max_overlap, float(np.max(overlapping.max_feature(_DEPTH), initial=0.0)))
    return _region(face_area, centroid_sum, overlap_sum, max_overlap, len(full_rows), len(partial), area)


def _whole_triangles(vertices, faces, depth, past, area, face_mask, eps1, eps2) -> ContactRegion:
    """Grabner's per-triangle rule (``method="triangle"`` of :func:`contact_region`); depth, past: (m, 3)."""
    shallow_enough, near_enough = depth < eps2, depth > -eps1
    # The gap range is taken over the corners inside B's border: past it there is no gap.
    counted = (face_mask & ~past.all(axis=1) & (shallow_enough & ~past).any(axis=1)
               & (near_enough & ~past).any(axis=1))
    face_area = np.zeros(len(faces))
    face_area[counted] = area[counted]
    weight = area[counted]
    centroid_sum = weight @ vertices[faces[counted]].mean(axis=1)
    # Corners past B's border have no meaningful gap: they add no overlap.
    counted_depth = np.where(past[counted], 0.0, np.maximum(depth[counted], 0.0))
    overlap_sum = float((weight * counted_depth.mean(axis=1)).sum())
    max_overlap = float(np.max(counted_depth, initial=0.0))
    return _region(face_area, centroid_sum, overlap_sum, max_overlap, 0, int(counted.sum()), area)


def with_sub_triangles(base: ContactRegion, pieces: ContactRegion, parent, split_faces, capped=False) -> ContactRegion:
    """The region of A whose faces ``split_faces`` (left out of ``base``) are measured by their sub-triangles.

    ``pieces`` is the :func:`contact_region` of the sub-triangles, ``parent`` the face of A each lies in
    (:class:`cartpipe.geometry.contact.refine.SubTriangles`).
    """
    face_area = base.face_area + np.bincount(parent, weights=pieces.face_area, minlength=len(base.face_area))
    centroid_sum, overlap_sum = np.zeros(3), 0.0
    for part in (base, pieces):
        if part.area > 0:
            centroid_sum = centroid_sum + part.centroid * part.area
            overlap_sum += part.mean_overlap * part.area
    max_overlap = float(np.nanmax([base.max_overlap, pieces.max_overlap, 0.0]))
    region = _region(face_area, centroid_sum, overlap_sum, max_overlap, base.full_faces, base.clipped_faces,
                     np.array([base.surface_area]))
    return dataclasses.replace(region, split_faces=len(split_faces), split_capped=bool(capped))


def corners_flagged(flag, faces) -> np.ndarray:
    """How many of each face's corners carry the (n,) bool per-vertex ``flag``: an (m,) uint8 array, 0-3.

    Examples
    --------
    >>> corners_flagged(np.array([True, False, True, True]), np.array([[0, 1, 2], [1, 2, 3]])).tolist()
    [2, 2]
    """
    flag = np.asarray(flag, dtype=np.uint8)
    return flag[faces[:, 0]] + flag[faces[:, 1]] + flag[faces[:, 2]]


def _region(face_area, centroid_sum, overlap_sum, max_overlap, full_faces, clipped_faces, area) -> ContactRegion:
    total = float(face_area.sum())
    centroid = np.asarray(centroid_sum, dtype=np.float64) / total if total > 0 else np.full(3, np.nan)
    mean_overlap = overlap_sum / total if total > 0 else float("nan")
    # No contact region: no overlap to report (null, never a silent zero), like its mean and centroid.
    max_overlap = max(max_overlap, 0.0) if total > 0 else float("nan")
    return ContactRegion(face_area, total, centroid, mean_overlap, max_overlap, full_faces, clipped_faces,
                         float(area.sum()))
