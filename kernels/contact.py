"""``contact``: contact area between two opposing cartilage surfaces (Grabner et al. 2007, 3.8, Fig. 9).

Two relaxed cartilage surfaces moved into their loaded relative position overlap; by
the Winkler elastic foundation model the overlapping area approximates the contact area
under load. A point of surface A is in contact when its signed gap to surface B lies in
``(-eps2, eps1)`` and its closest point on B is not on B's border. The area is measured
with sub-triangle accuracy: every triangle of A is clipped along the iso-lines of the
linearly interpolated gap (and of the margin to B's border), so it converges with the
square of the mesh spacing instead of jumping by whole triangles.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cartpipe import Input, KernelError, Mesh, Output, Param, kernel
from cartpipe.geometry.closest_point import ClosestPoints, TriangleMeshIndex
from cartpipe.geometry.contact_clip import ConvexPolygons
from cartpipe.geometry.normals import face_normals_at_scale, tilt_deg
from cartpipe.geometry.topology import EdgeReport, directed_edges, edge_report
from cartpipe.geometry.areas import normal_lengths, triangle_areas, triangle_normals
from cartpipe.geometry.closest_point import closest_on_boundary
from cartpipe.geometry.vertex_geometry import vertex_normals
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.facing import facing_faces

#: Grabner et al. 2007, Section 3.8: "We used eps1 = 0.01 mm and eps2 = 1 mm".
DEFAULT_EPS1_MM = 0.01
DEFAULT_EPS2_MM = 1.0
#: Default reach of the facing rule for closed solids (see :func:`facing_faces`).
DEFAULT_FACING_GAP_MM = 2.0
METHODS = ("clip", "triangle")
# Polygon features: position (0-2), overlap depth = -gap (3), margin to B's border (4).
_DEPTH, _MARGIN = 3, 4


class OpposingSurface:
    """Surface B prepared for contact queries: closest points, border, face normals.

    Whether a closest point lies on B's border is :func:`cartpipe.kernels.distance.closest_on_boundary`
    (a border edge or a border vertex, barycentric tolerance 1e-9).

    Parameters
    ----------
    vertices : (p, 3) float ndarray
    faces : (q, 3) int ndarray
    edges : cartpipe.geometry.topology.EdgeReport, optional
        Precomputed edge facts of ``faces``.
    """

    def __init__(self, vertices, faces, edges: EdgeReport | None = None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.index = TriangleMeshIndex(self.vertices, self.faces)
        self.edges = edges or edge_report(self.faces)
        self._border_index = None

    def face_normals(self, face) -> np.ndarray:
        """Normals (twice the area long) of the faces ``face``: asked for the few it needs, not all."""
        return triangle_normals(self.vertices, self.faces[face])

    def border_index(self) -> TriangleMeshIndex:
        """Closest-point index of the border polyline (its segments as degenerate triangles)."""
        if self._border_index is None:
            segments = directed_edges(self.faces)[self.edges.boundary_edge]
            self._border_index = TriangleMeshIndex(self.vertices, np.column_stack([segments, segments[:, 1]]))
        return self._border_index


@dataclass(frozen=True)
class SignedGap:
    """Signed gap from points of A to surface B (Grabner Fig. 9, steps 2 and 3).

    Attributes
    ----------
    gap : (n,) float ndarray
        ``|q - p|`` signed by ``(q - p) . n_A(p)``: positive where B lies ahead along A's
        outward normal (a gap), negative where B lies behind (the surfaces interpenetrate).
    past_border : (n,) bool ndarray
        The closest point q lies on B's border (an edge used by one face, or a border
        vertex): p lies beyond B's extent, the gap means nothing there (step 3).
    closest : ClosestPoints
        The closest points on B.
    """

    gap: np.ndarray
    past_border: np.ndarray
    closest: ClosestPoints

    def take(self, rows) -> "SignedGap":
        """The results for the points ``rows`` (an index array), in that order."""
        return SignedGap(self.gap[rows], self.past_border[rows], self.closest.take(rows))


def signed_gap(points, normals, surface: OpposingSurface) -> SignedGap:
    """Signed gap from points with outward normals to surface B.

    Parameters
    ----------
    points : (n, 3) float ndarray
        Vertices of A.
    normals : (n, 3) float ndarray
        A's outward unit vertex normals (pointing towards B where the surfaces face).
    surface : OpposingSurface
        Surface B.

    Returns
    -------
    SignedGap

    Notes
    -----
    The magnitude is the exact distance to B, so the gap is continuous across
    ``gap = 0`` whatever the sign there; it differs from the gap measured along A's
    normal by the factor ``cos`` of the angle between the normals (``1 - 2e-3`` at 4
    degrees), so the iso-lines ``gap = eps1`` hardly move.
    """
    closest = surface.index.exact(points, with_nearest_vertex=False)
    ahead = np.einsum("ij,ij->i", closest.point - points, normals)
    gap = np.where(ahead < 0, -closest.distance, closest.distance)
    on_border = closest_on_boundary(surface.faces, len(surface.vertices), closest.face, closest.barycentric,
                                    edges=surface.edges)
    return SignedGap(gap, on_border, closest)


def across_border(points, normals, gap: SignedGap, surface: OpposingSurface):
    """Margin to B's border, and the gap continued past it, at corners of triangles the border crosses.

    The margin is a signed distance to B's border measured along B: inside, the distance
    from the closest point on B to B's border polyline; past the border (closest point
    on the border), minus the offset of the point from the border across B's normal
    there. Both tend to 0 at the border line from either side, at the rate the foot of
    the point moves across it, so the linear interpolation of the margin places the
    border inside a triangle to second order.

    Past the border the distance to B is a distance to its rim, not a gap. The gap
    there is continued as the height of the point over the plane of B's face at the
    rim (normal oriented against A's), which equals the gap at the border line, so the
    ``eps`` iso-lines of the triangles the border crosses are not bent by the rim.

    Parameters
    ----------
    points : (k, 3) float ndarray
        Points of A (the corners of triangles that B's border crosses).
    normals : (k, 3) float ndarray
        A's unit normals there.
    gap : SignedGap
        Of ``points`` against B.
    surface : OpposingSurface
        Surface B.

    Returns
    -------
    margin : (k,) float ndarray
        >= 0 inside B's border, <= 0 past it.
    gap : (k,) float ndarray
        The signed gap, continued past the border.
    """
    margin = np.empty(len(points))
    continued = np.array(gap.gap, dtype=np.float64)
    past = gap.past_border
    if (~past).any():
        margin[~past] = surface.border_index().exact(gap.closest.point[~past], with_nearest_vertex=False).distance
    if past.any():
        normal = surface.face_normals(gap.closest.face[past])
        normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), np.finfo(float).tiny)
        normal *= -np.sign(np.einsum("ij,ij->i", normal, normals[past]))[:, None]
        offset = points[past] - gap.closest.point[past]
        height = np.einsum("ij,ij->i", offset, normal)
        margin[past] = -np.linalg.norm(offset - height[:, None] * normal, axis=1)
        continued[past] = height
    return margin, continued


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
        Largest interpenetration depth inside the region (0 without overlap).
    full_faces, clipped_faces : int
        Faces counted whole, and faces cut along an iso-line (or decided whole by the
        per-triangle rule, for ``method="triangle"``).
    surface_area : float
        Area of all the faces given (masked or not), mm^2: the contact fraction's denominator.
    """

    face_area: np.ndarray
    area: float
    centroid: np.ndarray
    mean_overlap: float
    max_overlap: float
    full_faces: int
    clipped_faces: int
    surface_area: float


def contact_region(vertices, faces, gap, *, eps1, eps2, past=None, margin=None, method="clip",
                   face_mask=None, face_areas=None) -> ContactRegion:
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
        :func:`cartpipe.kernels.area.triangle_areas` of ``faces``, when the caller has them.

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
    corners_past = corners_flagged(past, faces)
    inside = face_mask & (deepest < eps2) & (shallowest > -eps1) & (corners_past == 0)
    # Fully inside faces are exact as they are, unless the overlap starts inside them
    # (its integral needs the cut at gap = 0).
    full = inside & ((shallowest >= 0) | (deepest <= 0))
    # A face is out when no corner is in range; fmin/fmax skip corners without a gap (NaN).
    outside = (~face_mask | (np.fmin(np.fmin(*corner_depth[:2]), corner_depth[2]) >= eps2)
               | (np.fmax(np.fmax(*corner_depth[:2]), corner_depth[2]) <= -eps1) | (corners_past == 3))
    partial = np.flatnonzero(~full & ~outside)

    face_area[full] = area[full]
    weight = area[full]
    full_faces = faces[full]
    centroid_sum = weight @ (vertices[full_faces[:, 0]] + vertices[full_faces[:, 1]] + vertices[full_faces[:, 2]]) / 3
    overlap_sum = float(weight @ sum(np.maximum(d[full], 0.0) for d in corner_depth) / 3)
    max_overlap = float(np.max(deepest[full], initial=0.0))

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
    return _region(face_area, centroid_sum, overlap_sum, max_overlap, int(full.sum()), len(partial), area)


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
    return ContactRegion(face_area, total, centroid, mean_overlap, max(max_overlap, 0.0), full_faces, clipped_faces,
                         float(area.sum()))




@dataclass(frozen=True)
class ContactResult:
    """Everything :func:`measure_contact` finds on surface A.

    Attributes
    ----------
    region : ContactRegion
    gap : (n,) float ndarray
        Signed gap per vertex of A; NaN past B's border and off A's classified faces.
    in_contact : (n,) bool ndarray
        Vertices with ``-eps2 < gap < eps1`` inside B's border.
    past_border : (n,) bool ndarray
        Vertices whose closest point on B lies on B's border.
    opposed_fraction : float
        Among vertices within ``max(eps1, eps2)`` of B inside its border, the share whose
        normal opposes B's face normal at the closest point (1 when the surfaces face
        each other as they should; NaN when no vertex is that close).
    deepest_overlap : float
        Largest overlap depth inside B's border, also beyond ``eps2`` (mm).
    too_deep_vertices : int
        Vertices overlapping B by ``eps2`` or more (not in contact by the rule).
    seconds : dict
        Run time of the stages: ``signed_gap`` (normals, closest points on B, border
        test) and ``classify_and_clip`` (border margins, clipping, sums).
    """

    region: ContactRegion
    gap: np.ndarray
    in_contact: np.ndarray
    past_border: np.ndarray
    opposed_fraction: float
    deepest_overlap: float
    too_deep_vertices: int
    seconds: dict


def measure_contact(vertices_a, faces_a, surface_b: OpposingSurface, *, eps1=DEFAULT_EPS1_MM,
                    eps2=DEFAULT_EPS2_MM, method="clip", face_mask_a=None) -> ContactResult:
    """Contact of surface A against surface B (Grabner et al. 2007, 3.8, Fig. 9, steps 1-3).

    Parameters
    ----------
    vertices_a : (n, 3) float ndarray
    faces_a : (m, 3) int ndarray
        Surface A, consistently wound; its normals point towards B where they face.
    surface_b : OpposingSurface
        Surface B (its border bounds the region, step 3).
    eps1, eps2 : float
        Largest gap and largest overlap depth still in contact (mm).
    method : {"clip", "triangle"}
        See :func:`contact_region`.
    face_mask_a : (m,) bool ndarray, optional
        Faces of A that take part (the facing side of a closed solid); normals are
        computed from them alone.

    Returns
    -------
    ContactResult

    Examples
    --------
    The top of a 10 x 10 mm box 0.005 mm under the bottom of a larger box B:

    >>> import trimesh
    >>> a = trimesh.creation.box(extents=(10, 10, 1)); b = trimesh.creation.box(extents=(20, 20, 1))
    >>> top, bottom = a.faces[a.face_normals[:, 2] > 0.5], b.faces[b.face_normals[:, 2] < -0.5]
    >>> result = measure_contact(a.vertices, top, OpposingSurface(b.vertices + [0, 0, 1.005], bottom))
    >>> round(result.region.area, 9), round(result.region.mean_overlap, 9)
    (100.0, 0.0)
    """
    vertices_a = np.asarray(vertices_a, dtype=np.float64)
    faces_a = np.asarray(faces_a, dtype=np.int64)
    face_mask = np.ones(len(faces_a), dtype=bool) if face_mask_a is None else np.asarray(face_mask_a, dtype=bool)
    used = np.zeros(len(vertices_a), dtype=bool)
    used[faces_a[face_mask].ravel()] = True
    rows = np.flatnonzero(used)
    started = time.perf_counter()
    face_normals = triangle_normals(vertices_a, faces_a)
    normals = vertex_normals(vertices_a, faces_a[face_mask], face_normals[face_mask])[rows]
    found = signed_gap(vertices_a[rows], normals, surface_b)
    gap_found = time.perf_counter()

    gap = np.zeros(len(vertices_a))
    gap[rows] = found.gap
    past = np.zeros(len(vertices_a), dtype=bool)
    past[rows] = found.past_border
    margin = np.full(len(vertices_a), np.nan)
    clip_gap = gap.copy()
    corners_past = corners_flagged(past, faces_a)
    crossed = face_mask & (corners_past > 0) & (corners_past < 3)
    if method == "clip" and crossed.any():
        corners = np.unique(faces_a[crossed])
        local = np.searchsorted(rows, corners)
        margin[corners], clip_gap[corners] = across_border(vertices_a[corners], normals[local], found.take(local),
                                                           surface_b)
    region = contact_region(vertices_a, faces_a, clip_gap, eps1=eps1, eps2=eps2, past=past, margin=margin,
                            method=method, face_mask=face_mask, face_areas=normal_lengths(face_normals) / 2.0)

    inside = used & ~past
    near = ~found.past_border & (np.abs(found.gap) < max(eps1, eps2))
    opposition = np.einsum("ij,ij->i", normals[near], surface_b.face_normals(found.closest.face[near]))
    seconds = {"signed_gap": gap_found - started, "classify_and_clip": time.perf_counter() - gap_found}
    return ContactResult(
        region=region,
        gap=np.where(inside, gap, np.nan),
        in_contact=inside & (gap > -eps2) & (gap < eps1),
        past_border=past,
        opposed_fraction=float(np.mean(opposition < 0)) if near.any() else float("nan"),
        deepest_overlap=float(np.max(-gap[inside], initial=0.0)),
        too_deep_vertices=int(np.count_nonzero(inside & (gap <= -eps2))),
        seconds=seconds,
    )


def _prepare(ctx, mesh: Mesh, role: str) -> tuple[np.ndarray, EdgeReport]:
    """Faces of ``mesh`` wound so that normals point out of a closed solid, and its edge facts.

    The side a point overlaps from is read off the normals, so they must be consistent.
    """
    edges = mesh.edge_report
    if edges.inconsistent_edges:
        raise KernelError(
            f"{role} {mesh.label!r} has {edges.inconsistent_edges} edges with inconsistent winding: "
            "the side of a gap (overlap or not) is read off the normals",
            hint="add a `repair` step after its `load` (it orients the faces consistently)")
    if edges.nonmanifold_edges:
        ctx.warn(f"{role} {mesh.label!r} has {edges.nonmanifold_edges} non-manifold edges")
    faces = mesh.faces
    if edges.closed and enclosed_volume(mesh.vertices, faces) < 0:
        faces = faces[:, ::-1]  # a closed mesh has no border edges to re-index
        ctx.note(**{f"{role}_reoriented": True})
    return faces, edges


def _facing_masks(ctx, a, faces_a, closed_a, b, faces_b, closed_b, *, behind_mm, reach_mm, normal_radius_mm=0.0):
    """Faces of each surface that take part: all of an open scan, the facing side of a closed solid."""
    masks = []
    for role, mesh, faces, closed, other, other_faces in (
            ("surface_a", a, faces_a, closed_a, b, faces_b), ("surface_b", b, faces_b, closed_b, a, faces_a)):
        if not closed:
            masks.append(np.ones(len(faces), dtype=bool))
            continue
        mask = facing_faces(mesh.vertices, faces, other.vertices, other_faces, behind=behind_mm, max_gap=reach_mm,
                            normal_radius_mm=normal_radius_mm)
        if not mask.any():
            raise KernelError(
                f"no face of the closed {role} {mesh.label!r} faces the other surface within "
                f"{reach_mm:g} mm (or overlaps it by up to {behind_mm:g} mm)",
                hint="check that both surfaces are in the loaded pose (transform) and in mm, or raise facing_gap_mm")
        area = triangle_areas(mesh.vertices, faces)
        ctx.note(**{f"{role}_closed": True, f"{role}_facing_faces": int(mask.sum()),
                    f"{role}_facing_area_mm2": float(area[mask].sum())})
        if normal_radius_mm > 0:
            tilt = tilt_deg(face_normals_at_scale(mesh.vertices, faces, normal_radius_mm),
                            face_normals_at_scale(mesh.vertices, faces, 0.0))
            tilt = tilt[np.isfinite(tilt)]
            if len(tilt):
                ctx.note(**{f"{role}_facing_normal_tilt_deg": {
                    "median": round(float(np.median(tilt)), 2), "p95": round(float(np.percentile(tilt, 95)), 2),
                    "max": round(float(tilt.max()), 2)}})
        masks.append(mask)
    return masks


def _one_side(ctx, role, mesh, faces, mask, other, other_faces, other_mask, other_edges, eps1_mm, eps2_mm, method):
    """Measure ``mesh`` against the part ``other_mask`` of ``other``; note and warn about what it finds."""
    if other_mask.all():
        opposite = OpposingSurface(other.vertices, other_faces, other_edges)
    else:
        kept = Mesh.from_arrays(other.vertices, other_faces).submesh(other_mask)
        opposite = OpposingSurface(kept.vertices, kept.faces)
    result = measure_contact(mesh.vertices, faces, opposite, eps1=eps1_mm, eps2=eps2_mm, method=method,
                             face_mask_a=None if mask.all() else mask)
    region = result.region
    total_area = region.surface_area
    fraction = 100.0 * region.area / total_area
    finite = np.isfinite(result.gap)
    if not finite.any():
        raise KernelError(
            f"{role} {mesh.label!r} and {other.label!r} do not overlap: no point of one lies over the other "
            "(inside its border), so there is no gap to measure",
            hint="check that both surfaces are in the same frame, units and loaded pose (transform_a/transform_b)")
    smallest_gap = float(np.min(np.abs(result.gap), initial=np.inf, where=finite))
    ctx.note(**{
        f"{role}_area_mm2": total_area,
        f"{role}_vertices_in_contact": int(result.in_contact.sum()),
        f"{role}_vertices_past_border": int(result.past_border.sum()),
        f"{role}_faces_whole": region.full_faces,
        f"{role}_faces_clipped" if method == "clip" else f"{role}_faces_counted": region.clipped_faces,
        f"{role}_smallest_abs_gap_mm": smallest_gap,
        f"{role}_normals_opposed_fraction": result.opposed_fraction,
        f"{role}_seconds": {stage: round(t, 3) for stage, t in result.seconds.items()},
    })
    if region.area == 0:
        ctx.warn(f"{role} {mesh.label!r}: no contact found (smallest |gap| {smallest_gap:.4g} mm, "
                 f"eps1 {eps1_mm:g} mm); are the surfaces in their loaded pose?")
    if result.too_deep_vertices:
        ctx.warn(f"{role} {mesh.label!r}: {result.too_deep_vertices} vertices overlap the other surface by "
                 f"eps2 = {eps2_mm:g} mm or more (deepest {result.deepest_overlap:.3g} mm); they are not counted "
                 "as contact: check the registration, or raise eps2_mm if the cartilage deforms that much")
    if result.opposed_fraction < 0.5:
        ctx.warn(f"{role} {mesh.label!r}: where the surfaces are close, {100 * (1 - result.opposed_fraction):.0f} % "
                 "of its normals point the same way as the other surface's: each surface's normals must point "
                 "towards the other, or overlaps are read as gaps")
    return result, fraction


def _contact_fields(result: ContactResult) -> dict:
    overlap = np.where(result.in_contact, -result.gap, np.nan)
    return {"gap": result.gap, "in_contact": result.in_contact, "overlap": overlap}


@kernel(
    "contact",
    pops=[
        Input("surface_a", description="cartilage surface A in the loaded pose, normals towards B"),
        Input("surface_b", description="opposing cartilage surface B in the same frame, normals towards A"),
    ],
    pushes=[
        Output("surface_b", like="surface_b", adds_fields=("gap", "in_contact", "overlap"), fields_when={"both": True},
               description="B; with both: true it carries the fields gap, in_contact and overlap against A"),
        Output("surface_a", like="surface_a", adds_fields=("gap", "in_contact", "overlap"),
               description="A with per-vertex gap (mm, NaN past B's border), in_contact (bool) and "
                           "overlap (-gap where in contact, else NaN: the Fig. 12 map)"),
        Output("contact_area", unit="mm^2", description="area of A in contact with B (sub-triangle accurate)"),
        Output("contact_fraction", unit="%", description="contact area in % of A's total area (Grabner Table 3)"),
        Output("max_overlap", unit="mm", description="largest interpenetration depth inside the contact region"),
        Output("mean_overlap", unit="mm",
               description="mean interpenetration depth max(0, -gap) over the contact region"),
        Output("contact_centroid_x", unit="mm", description="x of the contact region's area centroid on A"),
        Output("contact_centroid_y", unit="mm", description="y of the contact region's area centroid on A"),
        Output("contact_centroid_z", unit="mm", description="z of the contact region's area centroid on A"),
        Output("contact_area_b", unit="mm^2", description="with both: true, the contact area on B (else NaN)"),
        Output("contact_fraction_b", unit="%", description="with both: true, in % of B's area (else NaN)"),
    ],
    params=[
        Param("eps1_mm", float, DEFAULT_EPS1_MM, unit="mm", min=0,
              description="largest gap still in contact (Grabner: 0.01 mm, the surface uncertainty)"),
        Param("eps2_mm", float, DEFAULT_EPS2_MM, unit="mm", min=0,
              description="largest overlap depth still in contact (Grabner: 1 mm, the deformation)"),
        Param("both", bool, False, description="also classify B against A"),
        Param("method", str, "clip", choices=METHODS,
              description="clip: cut triangles along the iso-lines; triangle: Grabner's whole-triangle decision"),
        Param("facing_gap_mm", float, DEFAULT_FACING_GAP_MM, unit="mm", min=0,
              description="closed solids only: faces looking at the other surface across up to this gap "
                          "form its articular side"),
        Param("normal_radius_mm", float, 0.0, unit="mm", min=0,
              description="closed solids only: the facing rule looks along the face normals at this scale "
                          "(0, default: each face's own normal; at 1 mm a solid's sharp rim starts to face)"),
    ],
)
def contact(ctx, surface_a, surface_b, *, eps1_mm, eps2_mm, both, method, facing_gap_mm, normal_radius_mm=0.0):
    """Contact area between two opposing cartilage surfaces (Grabner et al. 2007, 3.8, Fig. 9).

    The two relaxed surfaces must already be in their loaded relative position
    (``transform``); where they overlap is, by the Winkler elastic foundation model,
    the contact area under load. Every vertex p of A gets a signed gap to B: the
    distance to its closest point q on B, positive when q lies ahead of p along A's
    outward normal (area-weighted vertex normal; a gap), negative when behind (the
    surfaces interpenetrate: an overlap). A point is in contact when
      1. ``-eps2_mm < gap < eps1_mm`` (Fig. 9 step 1: eps1 allows for the surface
         uncertainty, eps2 for the deformation),
      2. with the side read off A's normal (step 2), and
      3. its closest point on B is not on B's border: there A extends past B and the
         distance says nothing about contact (step 3). B's border includes its holes.

    ``method: clip`` (default) goes beyond the paper's per-triangle decision: each
    triangle of A is cut along the iso-lines ``gap = eps1``, ``gap = -eps2`` of the
    linearly interpolated gap and along B's border (where a signed margin to the border,
    measured along B, crosses zero), so the area converges with the square of the mesh
    spacing. ``method: triangle`` counts a triangle whole when its gap range meets
    ``(-eps2, eps1)`` and not all its corners are past B's border (the paper).

    Pushes B, then A with the per-vertex fields ``gap`` (mm; NaN past B's border),
    ``in_contact`` and ``overlap`` (``-gap`` in contact, NaN elsewhere: render it for a
    map like the paper's Fig. 12), then ``contact_area`` (mm^2), ``contact_fraction``
    (% of A's total area, as the paper's Table 3), ``max_overlap`` and ``mean_overlap`` (mm, the
    interpenetration ``max(0, -gap)`` inside the contact region; the mean is over the
    whole region), the region's area centroid on A (mm), and with ``both: true`` the
    same classification of B against A (``contact_area_b``, ``contact_fraction_b``,
    and B's fields; NaN otherwise).

    Closed solids (MRI/CT segmentations such as the libhip cartilage) are handled by a
    facing rule: a face of a closed surface takes part when the ray along its outward
    normal, started ``eps2_mm`` under it, first meets the other surface within
    ``eps2_mm + max(facing_gap_mm, eps1_mm)`` on a face whose normal opposes it. With
    ``normal_radius_mm`` > 0 the ray follows the face normal at that scale where it is within
    30 degrees of the face's own (noise, not a feature). The default is 0: the rule is
    insensitive to noise tilt (a tilted face in the middle of the articular side still sees
    the other surface across the small gap), while at 1 mm the side wall next to a sharp rim
    turns towards the other surface and joins the facing side (+1.2 % contact area on the
    analytic box-and-slab test). That
    keeps the articular side looking at the other surface and drops the bone side and the far
    side of a thin solid; the facing part of B is what A is measured against (its
    border is the articular border), and A's fraction stays relative to A's total area.
    Open scans are used whole. The step reports how many vertices were past B's border,
    how many faces were clipped, the smallest gap, and warns when no contact is found,
    when A penetrates B deeper than eps2 (not counted) or when the normals of the two
    surfaces do not oppose each other.
    """
    if eps1_mm == 0 and eps2_mm == 0:
        raise KernelError("eps1_mm and eps2_mm are both 0: no point can be in contact",
                          hint="Grabner et al. use eps1_mm: 0.01 and eps2_mm: 1.0")
    faces_a, edges_a = _prepare(ctx, surface_a, "surface_a")
    faces_b, edges_b = _prepare(ctx, surface_b, "surface_b")
    mask_a, mask_b = _facing_masks(ctx, surface_a, faces_a, edges_a.closed, surface_b, faces_b, edges_b.closed,
                                   behind_mm=eps2_mm, reach_mm=max(facing_gap_mm, eps1_mm),
                                   normal_radius_mm=normal_radius_mm)
    ctx.note(eps1_mm=eps1_mm, eps2_mm=eps2_mm, method=method)
    result_a, fraction_a = _one_side(ctx, "surface_a", surface_a, faces_a, mask_a, surface_b, faces_b, mask_b,
                                     edges_b, eps1_mm, eps2_mm, method)
    region = result_a.region
    settings = f"eps1 {eps1_mm:g} mm, eps2 {eps2_mm:g} mm, {method}"
    pushed_a = surface_a.with_fields(vertex=_contact_fields(result_a), step=f"contact ({settings})")
    area_b = fraction_b = float("nan")
    pushed_b = surface_b
    if both:
        result_b, fraction_b = _one_side(ctx, "surface_b", surface_b, faces_b, mask_b, surface_a, faces_a, mask_a,
                                         edges_a, eps1_mm, eps2_mm, method)
        area_b = result_b.region.area
        pushed_b = surface_b.with_fields(vertex=_contact_fields(result_b),
                                         step=f"contact against {surface_a.label} ({settings})")
    return (pushed_b, pushed_a, region.area, fraction_a, region.max_overlap, region.mean_overlap,
            *(float(x) for x in region.centroid), area_b, fraction_b)
