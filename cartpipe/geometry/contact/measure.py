"""Contact of surface A against surface B: signed gaps, the border margins, the clipped region."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_normals
from cartpipe.geometry.chord_sag import SAG_FACTOR, chord_sag
from cartpipe.geometry.contact.refine import split_where_not_linear
from cartpipe.geometry.contact.region import ContactRegion, contact_region, corners_flagged, with_sub_triangles
from cartpipe.geometry.contact.surface import OpposingSurface, across_border, signed_gap
from cartpipe.geometry.vertex_geometry import vertex_normals

#: Grabner et al. 2007, Section 3.8: "We used eps1 = 0.01 mm and eps2 = 1 mm".
DEFAULT_EPS1_MM = 0.01
DEFAULT_EPS2_MM = 1.0
#: An overlap deeper than eps2 must lie behind the vertex within 60 degrees of its normal (see measure_contact).
BESIDE_COS = 0.5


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
        Run time of the stages: ``signed_gap`` (normals unless given, closest points on B,
        border test) and ``classify_and_clip`` (border margins, clipping, sums).
    beside_vertices : int
        Vertices whose closest point on B lies behind them but which are no overlap: farther than
        ``eps2`` with the closest point beside them (more than 60 degrees off the normal), or in
        front of B's face there. Read as gaps.
    opposed_vertices : (n,) int8 ndarray
        Per vertex of A, 1 where it counts for ``opposed_fraction`` as opposed, 0 as not, -1
        where it does not count (for the fraction part by part).
    in_front_of_b : (n,) bool ndarray
        Those of them on the side of B its normal at the closest point points to.
    triangulation_sag : float
        How far the two triangulations depart from the smooth surfaces through their corners in
        the contact zone (mm): the area-weighted median, over A's faces with a corner in
        contact, of the chord sag of the face plus that of B's faces under its corners
        (:func:`triangulation_sag`). NaN without contact. Where it exceeds eps1, the gap
        between touching surfaces is set by the meshes, and so is the area.
    """

    region: ContactRegion
    gap: np.ndarray
    in_contact: np.ndarray
    past_border: np.ndarray
    opposed_fraction: float
    deepest_overlap: float
    too_deep_vertices: int
    seconds: dict
    beside_vertices: int = 0
    triangulation_sag: float = float("nan")
    opposed_vertices: np.ndarray | None = None
    in_front_of_b: np.ndarray | None = None


def _sub_triangles(vertices, faces, gap, face_normals, face_areas, candidate_mask, vertex_normals, surface_b,
                   sag_b, eps1, eps2):
    """:func:`split_where_not_linear` of the candidate faces, their reach the chord sags of A and of B under them.

    ``sag_b``: per vertex of A, the chord sag of B's face closest to it.
    """
    candidates = np.flatnonzero(candidate_mask)
    corner_faces = faces if len(candidates) == len(faces) else faces[candidates]
    reach = chord_sag(vertices, corner_faces, vertex_normals)
    reach += np.maximum(np.maximum(sag_b[corner_faces[:, 0]], sag_b[corner_faces[:, 1]]), sag_b[corner_faces[:, 2]])

    def unit_normals(face):
        return face_normals[face] / np.maximum(2.0 * face_areas[face], np.finfo(float).tiny)[:, None]

    def signed(points, normals):
        return _signed_gap_facing(points, normals, surface_b, eps2)[0].as_pair()

    return split_where_not_linear(vertices, faces, gap, unit_normals, surface_b, candidates, reach,
                                  eps1=eps1, eps2=eps2, signed=signed)


def triangulation_sag(vertices, faces, face_areas, vertex_normals, sag_b_at_vertex) -> float:
    """Area-weighted median, over ``faces``, of each face's chord sag plus the largest of B's under its corners.

    Two meshes of one smooth surface (A's cartilage lying on B's) are each up to their chord
    sags off it, so where the surfaces touch the gap between the meshes is of that size
    whatever the joint does. On the libhip m3 hip (femoral against acetabular cartilage, edges
    0.4-1.9 mm) it is 0.045 mm; there the contact area at eps1 0.01 mm read 352.9 mm^2 on the
    published mesh and 285.5 and 335.4 mm^2 on isotropic remeshes of it at 0.8 and 0.4 mm (the same
    surface), at eps1 0.05 mm 958.4, 946.2 and 955.2 mm^2.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (k, 3) int ndarray
        A's faces in the contact zone.
    face_areas : (k,) float ndarray
    vertex_normals : (n, 3) float ndarray
        A's unit vertex normals.
    sag_b_at_vertex : (n,) float ndarray
        Chord sag of B's face closest to each vertex of A.

    Returns
    -------
    float
        In mm, as the sag itself (the bounds of :func:`cartpipe.geometry.chord_sag.chord_sag`
        divided by its safety factor); NaN for no faces.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); n = np.tile([0., 0, 1], (3, 1))
    >>> triangulation_sag(v, np.array([[0, 1, 2]]), np.array([0.5]), n, np.full(3, 0.02))
    0.01
    """
    if not len(faces):
        return float("nan")
    corners = np.asarray(faces)
    sag = chord_sag(vertices, corners, vertex_normals)
    sag += np.maximum(np.maximum(sag_b_at_vertex[corners[:, 0]], sag_b_at_vertex[corners[:, 1]]),
                      sag_b_at_vertex[corners[:, 2]])
    order = np.argsort(sag, kind="stable")
    weight = np.cumsum(np.asarray(face_areas, dtype=np.float64)[order])
    middle = order[min(int(np.searchsorted(weight, 0.5 * weight[-1])), len(order) - 1)]
    return float(sag[middle] / SAG_FACTOR)


def _scattered(values, rows, n):
    """(n, ...) zeros with ``values`` at ``rows``."""
    out = np.zeros((n,) + values.shape[1:])
    out[rows] = values
    return out


def _signed_gap_facing(points, normals, surface_b, eps2):
    """:func:`signed_gap`, with what cannot be an overlap read as a gap.

    * Behind by eps2 or more, but with the closest point beside the vertex (more than 60 degrees
      off its normal): the vertex does not face B there (the side of a plateau, 10 mm from the
      condyle), so its sign says nothing and it is no overlap. Read as a gap, it neither counts
      as too deep nor makes the clipping run a contact band through its triangles.
    * Behind, but in front of B's face at the closest point (within 60 degrees of its normal):
      a point outside B is not inside it, whatever A's normal says. B's far side seen from A
      with ``both: true`` (femoral vertices 30-47 mm from the tibial plateau read as overlaps
      "deeper than eps2", and counted as contact once eps2 was raised as the warning advised).

    Returns the SignedGap and the mask of the points read so.
    """
    found = signed_gap(points, normals, surface_b)
    along = np.einsum("ij,ij->i", found.closest.point - points, normals)
    beside = (found.gap <= -eps2) & (along > -BESIDE_COS * found.closest.distance)
    behind = np.flatnonzero((found.gap < 0) & ~beside)
    if len(behind):
        face_normal = surface_b.face_normals(found.closest.face[behind])
        outward = np.einsum("ij,ij->i", points[behind] - found.closest.point[behind], face_normal)
        in_front = outward > BESIDE_COS * found.closest.distance[behind] * np.linalg.norm(face_normal, axis=1)
        beside[behind[in_front]] = True
    if beside.any():
        found = dataclasses.replace(found, gap=np.where(beside, -found.gap, found.gap))
    return found, beside


def measure_contact(vertices_a, faces_a, surface_b: OpposingSurface, *, eps1=DEFAULT_EPS1_MM,
                    eps2=DEFAULT_EPS2_MM, method="clip", face_mask_a=None, face_normals_a=None, face_areas_a=None,
                    vertex_normals_a=None) -> ContactResult:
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
    face_normals_a : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces_a`` (``mesh.face_normal_vectors``),
        when the caller has them.
    face_areas_a : (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_areas` of ``faces_a`` (``mesh.face_areas``), when
        the caller has them.
    vertex_normals_a : (n, 3) float ndarray, optional
        :func:`cartpipe.geometry.vertex_geometry.vertex_normals` of ``faces_a``, when the caller
        has them; only without ``face_mask_a`` (a facing side's normals come from its faces alone).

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
    if face_mask_a is not None and vertex_normals_a is not None:
        raise ValueError("vertex_normals_a are those of all of A's faces: pass them without face_mask_a")
    # Without a mask every face takes part: the (m, 3) arrays are used as they are, not copied by masking.
    face_mask = np.ones(len(faces_a), dtype=bool) if face_mask_a is None else np.asarray(face_mask_a, dtype=bool)
    faces_in = faces_a if face_mask_a is None else faces_a[face_mask]
    used = np.zeros(len(vertices_a), dtype=bool)
    used[faces_in.ravel()] = True
    rows = np.flatnonzero(used)
    started = time.perf_counter()
    face_normals = triangle_normals(vertices_a, faces_a) if face_normals_a is None else face_normals_a
    if vertex_normals_a is None:
        vertex_normals_a = vertex_normals(vertices_a, faces_in,
                                          face_normals if face_mask_a is None else face_normals[face_mask])
    every_vertex = len(rows) == len(vertices_a)  # a scan: no copies of the (n, 3) arrays
    normals = vertex_normals_a if every_vertex else vertex_normals_a[rows]
    points = vertices_a if every_vertex else vertices_a[rows]
    found, beside = _signed_gap_facing(points, normals, surface_b, eps2)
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
                                                           surface_b, deep=eps2, facing_cos=BESIDE_COS)
    face_areas = normal_lengths(face_normals) / 2.0 if face_areas_a is None else face_areas_a
    region_args = dict(eps1=eps1, eps2=eps2, past=past, margin=margin, method=method, face_areas=face_areas,
                       corners_past=corners_past)
    split_started = time.perf_counter()
    normals_all = vertex_normals_a if every_vertex else _scattered(normals, rows, len(vertices_a))
    sag_b = np.zeros(len(vertices_a))
    sag_b[rows] = surface_b.chord_sag()[found.closest.face]
    split = None
    if method == "clip":
        split = _sub_triangles(vertices_a, faces_a, gap, face_normals, face_areas, face_mask & (corners_past == 0),
                               normals_all, surface_b, sag_b, eps1, eps2)
    split_seconds = time.perf_counter() - split_started
    if split is not None and len(split.split_faces):
        whole = face_mask.copy()
        whole[split.split_faces] = False
        base = contact_region(vertices_a, faces_a, clip_gap, face_mask=whole, **region_args)
        k = len(split.parent)
        pieces = contact_region(split.corners.reshape(-1, 3), np.arange(3 * k).reshape(k, 3), split.gap.ravel(),
                                eps1=eps1, eps2=eps2)
        region = with_sub_triangles(base, pieces, split.parent, split.split_faces, split.capped)
    else:
        region = contact_region(vertices_a, faces_a, clip_gap, face_mask=face_mask, **region_args)
        if split is not None and split.capped:
            region = dataclasses.replace(region, split_capped=True)

    inside = used & ~past
    in_contact = inside & (gap > -eps2) & (gap < eps1)
    zone = face_mask & (corners_past == 0) & in_contact[faces_a].any(axis=1)
    sag = triangulation_sag(vertices_a, faces_a[zone], face_areas[zone], normals_all, sag_b)
    near = ~found.past_border & (np.abs(found.gap) < max(eps1, eps2))
    opposition = np.einsum("ij,ij->i", normals[near], surface_b.face_normals(found.closest.face[near]))
    opposed_vertices = np.full(len(vertices_a), -1, dtype=np.int8)
    opposed_vertices[rows[near]] = opposition < 0
    # Which of them lie in front of B (on the side its normal points to), as A's vertices in contact do.
    front_of_b = np.zeros(len(vertices_a), dtype=bool)
    front_of_b[rows[near]] = np.einsum("ij,ij->i", points[near] - found.closest.point[near],
                                       surface_b.face_normals(found.closest.face[near])) > 0
    seconds = {"signed_gap": gap_found - started, "classify_and_clip": time.perf_counter() - gap_found,
               "sub_triangle_gaps": split_seconds}
    return ContactResult(
        region=region,
        gap=np.where(inside, gap, np.nan),
        in_contact=in_contact,
        past_border=past,
        opposed_fraction=float(np.mean(opposition < 0)) if near.any() else float("nan"),
        deepest_overlap=float(np.max(-gap[inside], initial=0.0)),
        too_deep_vertices=int(np.count_nonzero(inside & (gap <= -eps2))),
        seconds=seconds,
        beside_vertices=int(np.count_nonzero(beside)),
        triangulation_sag=sag,
        opposed_vertices=opposed_vertices,
        in_front_of_b=front_of_b,
    )
