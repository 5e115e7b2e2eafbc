"""Thickness of a closed cartilage solid (a segmentation) from the bone vertices under its footprint.

The rays start at the bone vertices, along the bone normals at ``normal_radius_mm``, and the
thickness is the length of each ray inside the solid, by the rule of
:mod:`cartpipe.geometry.solid_thickness` (footprint, side wall, exit). The side-wall test
looks at the solid's face normals at the same scale, diffused over its articular side only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_areas, triangle_normals
from cartpipe.geometry.boundary import edge_connected_face_labels
from cartpipe.geometry.enclosed_volume import component_volumes, enclosed_volume
from cartpipe.geometry.outward_parts import parts_wound_outwards
from cartpipe.geometry.facing import bone_facing_faces
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.normals import face_normals_at_scale, vertex_normals_at_scale
from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.positions import surface_at_scale
from cartpipe.geometry.solid_thickness import OUTSIDE_FOOTPRINT, SolidThickness, solid_thickness_along_normals
from cartpipe.geometry.thickness.checks import (
    INTERPENETRATION_SHARE,
    refuse_coincident,
    refuse_inconsistent_winding,
    refuse_small_footprint,
)
from cartpipe.geometry.vertex_geometry import vertex_areas


#: A part of the solid whose footprint covers less than this share of its bone side (half its area)
#: does not sit on this bone (a part of the other joint surface touching this one): its rays are
#: off the footprint and it is named as unmeasured.
STRAY_PART_SHARE = 0.1


@dataclass(frozen=True)
class ClosedSolidThickness:
    """Result of :func:`closed_solid_thickness`.

    Attributes
    ----------
    rays : SolidThickness
        Per bone vertex: thickness (NaN unless a sample), category, entry, depth inside.
    bone_face_mask : (q,) bool ndarray
        Bone faces whose three vertices are under the footprint (the map's mesh).
    solid_volume : float
        Volume of the solid (mm^3, positive).
    reoriented : bool
        The solid's faces were wound inwards and have been reversed.
    directions, raw_directions : (p, 3) float ndarray
        The ray directions used and the bone's raw one-ring normals.
    vertex_part : (p,) int ndarray
        Per bone vertex under the footprint, the part (edge-connected component) of the solid its
        ray measures; -1 elsewhere.
    part_areas : (k,) float ndarray
        Area of every part of the solid (mm^2).
    parts_reversed : int
        Parts wound inwards (not a cavity inside another part) whose faces were reversed.
    area_past_bone_end : float
        Area of the solid (mm^2) past the end of an open bone: :func:`area_past_bone_end`
        (0 for a closed bone).
    solid_area : float
        Area of the whole solid (mm^2).
    footprint_area, bone_side_area : float
        The bone's area under the footprint, and half the area of the solid's measured parts
        (a thin layer's bone side), mm^2: the libhip hips' footprints cover 92-95 % of it.
    part_footprint_share : (k,) float ndarray
        The same share for every part (NaN for a part with no bone under it).
    """

    rays: SolidThickness
    bone_face_mask: np.ndarray
    solid_volume: float
    reoriented: bool
    directions: np.ndarray
    raw_directions: np.ndarray
    vertex_part: np.ndarray
    part_areas: np.ndarray
    parts_reversed: int = 0
    area_past_bone_end: float = 0.0
    solid_area: float = 0.0
    footprint_area: float = 0.0
    bone_side_area: float = 0.0
    part_footprint_share: np.ndarray | None = None

    @property
    def lonely_parts(self) -> np.ndarray:
        """Parts of the solid with no bone vertex under them (not measured)."""
        rays = np.bincount(self.vertex_part[self.vertex_part >= 0], minlength=len(self.part_areas))
        return np.flatnonzero(rays == 0)

    @property
    def n_rays(self) -> int:
        return int(self.rays.footprint.sum())

    @property
    def n_misses(self) -> int:
        return self.n_rays - self.rays.counts()["sample"]


def closed_solid_thickness(solid_vertices, solid_faces, bone_vertices, bone_faces, *, solid_report, bone_closed,
                           max_distance=10.0, max_gap=0.5, wall_angle_deg=60.0, normal_radius_mm=1.0,
                           positions="as_is", flip=False, bone_operator=None, bone_face_areas=None,
                           solid_face_labels=None, labels=("cartilage", "bone")) -> ClosedSolidThickness:
    """Thickness of a closed solid along the bone normals, from the bone vertices under its footprint.

    Parameters
    ----------
    solid_vertices : (n, 3) float ndarray
    solid_faces : (m, 3) int ndarray
        The closed cartilage solid (either winding; an inward one is reversed).
    bone_vertices : (p, 3) float ndarray
    bone_faces : (q, 3) int ndarray
        The bone, normals pointing out of it.
    solid_report : cartpipe.geometry.topology.EdgeReport
        The solid's edge report (``mesh.edge_report``).
    bone_closed : bool
        Whether the bone is closed (then its volume must exceed the solid's).
    max_distance, max_gap, wall_angle_deg : float
        As in :func:`cartpipe.geometry.solid_thickness.solid_thickness_along_normals`.
    normal_radius_mm : float
        Scale of the bone normals and of the solid's wall normals.
    positions : {"as_is", "at_scale"}
        ``at_scale`` starts the rays at the bone positions at that scale.
    flip : bool
        Reverse the bone normals.
    bone_operator : AveragingOperator, optional
        :func:`cartpipe.geometry.normals.averaging_operator` of the bone, when the caller keeps one.
    bone_face_areas : (q,) float ndarray, optional
        Areas of the bone faces.
    solid_face_labels : (m,) int ndarray, optional
        Edge-connected component of every solid face (``mesh.face_labels``): a solid of several
        parts (two compartments segmented apart) is measured part by part (``vertex_part``), and a
        part wound inwards is reversed on its own. Computed when not given.
    labels : (str, str)
        Labels of the solid and the bone, for messages.

    Returns
    -------
    ClosedSolidThickness

    Raises
    ------
    InputError
        Inconsistent winding, swapped inputs (the solid encloses more than a closed bone), no or too
        small a footprint, interpenetration, every ray missing, or a zero median thickness.

    Examples
    --------
    A 2 mm slab standing on a bone plate: 2 mm under it.

    >>> import trimesh
    >>> from cartpipe.geometry.topology import edge_report
    >>> slab = trimesh.creation.box(extents=(4, 4, 2)); _ = slab.apply_translation((0, 0, 1))
    >>> plate = trimesh.creation.box(extents=(8, 8, 1), subdivisions=0)
    >>> plate = trimesh.creation.box(extents=(8, 8, 1)).subdivide().subdivide().subdivide()
    >>> _ = plate.apply_translation((0, 0, -0.5))
    >>> r = closed_solid_thickness(slab.vertices, slab.faces, plate.vertices, plate.faces,
    ...                            solid_report=edge_report(slab.faces), bone_closed=False, normal_radius_mm=0.0)
    >>> bool(np.allclose(r.rays.thickness[r.rays.footprint & np.isfinite(r.rays.thickness)], 2.0))
    True
    """
    solid_label, bone_label = labels
    solid_vertices = np.asarray(solid_vertices, dtype=np.float64)
    bone_vertices = np.asarray(bone_vertices, dtype=np.float64)
    faces = np.asarray(solid_faces, dtype=np.int64)
    bone_faces = np.asarray(bone_faces, dtype=np.int64)
    if solid_report.inconsistent_edges:
        raise InputError(f"cartilage solid {solid_label!r} has {solid_report.inconsistent_edges} edges with "
                         "inconsistent winding, so inside and outside are undefined",
                         hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently')")
    if solid_face_labels is None:
        solid_face_labels = edge_connected_face_labels(faces)
    volume = enclosed_volume(solid_vertices, faces)
    faces, parts_reversed = parts_wound_outwards(solid_vertices, faces, solid_face_labels, volume)
    if parts_reversed:
        volume = enclosed_volume(solid_vertices, faces)
    reoriented = volume < 0
    if reoriented:
        faces, volume = faces[:, ::-1], -volume
    if bone_closed:
        bone_volume = abs(enclosed_volume(bone_vertices, bone_faces))
        if volume >= bone_volume:
            raise InputError(
                f"the cartilage solid {solid_label!r} encloses {volume:.4g} mm^3, the bone {bone_label!r} only "
                f"{bone_volume:.4g} mm^3: the two inputs look swapped",
                hint="give the cartilage segmentation as `cartilage` and the bone as `bone`")
    refuse_inconsistent_winding(bone_faces, len(bone_vertices), what=f"bone mesh {bone_label!r}")
    raw = vertex_normals_at_scale(bone_vertices, bone_faces, 0.0)
    if positions == "at_scale":
        used, origins = surface_at_scale(bone_vertices, bone_faces, normal_radius_mm, operator=bone_operator,
                                         raw_normals=raw)
    else:
        used = vertex_normals_at_scale(bone_vertices, bone_faces, normal_radius_mm, operator=bone_operator)
        origins = bone_vertices
    if flip:
        used = -used
    wall_normals = articular_face_normals(solid_vertices, faces, bone_vertices, bone_faces, normal_radius_mm, max_gap)
    rays = _part_by_part(origins, used, solid_vertices, faces, solid_face_labels, wall_normals, bone_vertices,
                         bone_faces, max_gap=max_gap, max_distance=max_distance, wall_angle_deg=wall_angle_deg)
    counts = rays.counts()
    footprint = rays.footprint
    n_rays = int(footprint.sum())
    if n_rays == 0:
        raise InputError(
            f"no bone vertex of {bone_label!r} lies under the cartilage solid {solid_label!r} (on it, inside it, "
            f"or facing it across at most {max_gap:g} mm)",
            hint="check that the cartilage and bone inputs are not swapped, that they share a frame and units "
                 "(--set units=m for metres), and that the bone's normals point out of it")
    solid_face_areas = triangle_areas(solid_vertices, faces)
    part_areas = np.bincount(solid_face_labels, weights=solid_face_areas)
    vertex_part = np.where(rays.first_face >= 0, solid_face_labels[np.maximum(rays.first_face, 0)], -1)
    bone_vertex_areas = vertex_areas(bone_vertices, bone_faces, bone_face_areas)
    part_footprint = np.bincount(vertex_part[footprint], weights=bone_vertex_areas[footprint],
                                 minlength=len(part_areas))
    # A part whose footprint is a sliver of its bone side does not sit on this bone: the acetabular
    # cartilage exported with the femoral one and touching it (m3 without gap) met 8 rays from the
    # femur at the femoral cartilage's rim, so it was measured (0.45-0.56 mm, in the femoral map)
    # instead of named as having no bone under it. Its rays are off the footprint.
    stray = (part_footprint > 0) & (part_footprint < STRAY_PART_SHARE * 0.5 * part_areas)
    on_stray = footprint & (vertex_part >= 0) & stray[np.maximum(vertex_part, 0)]
    if on_stray.any() and (footprint & ~on_stray).any():
        off = np.flatnonzero(on_stray)
        rays.category[off] = OUTSIDE_FOOTPRINT
        for values in (rays.thickness, rays.entry, rays.depth_inside):
            values[off] = np.nan
        rays.first_face[off] = -1
        if rays.exits_beyond is not None:
            rays.exits_beyond[off] = False
        vertex_part[off] = -1
        footprint = rays.footprint
        n_rays = int(footprint.sum())
        counts = rays.counts()
    measured_parts = np.bincount(vertex_part[vertex_part >= 0], minlength=len(part_areas)) > 0
    # A thin layer's bone side is about half its surface; the footprint should cover most of that
    # (of the parts that have a bone under them: a part with none is named by the caller).
    footprint_area = float(bone_vertex_areas[footprint].sum())
    bone_side_area = 0.5 * float(part_areas[measured_parts].sum())
    refuse_small_footprint(footprint_area, bone_side_area, cartilage=solid_label, bone=bone_label)
    # The same share part by part: a part lifted off the bone is diluted by the others pooled.
    under = footprint & (vertex_part >= 0)
    part_share = np.full(len(part_areas), np.nan)
    part_share[measured_parts] = (np.bincount(vertex_part[under], weights=bone_vertex_areas[under],
                                              minlength=len(part_areas))[measured_parts]
                                  / np.maximum(0.5 * part_areas[measured_parts], np.finfo(float).tiny))
    depth = rays.depth_inside[footprint]
    deep = np.isfinite(depth) & (depth > max_gap)
    if deep.mean() > INTERPENETRATION_SHARE:
        raise InputError(
            f"the bone {bone_label!r} lies inside the cartilage solid {solid_label!r} by more than "
            f"{max_gap:g} mm at {100 * deep.mean():.0f} % of the footprint: the surfaces "
            "interpenetrate", hint="check the registration of the two files (same segmentation, same frame)")
    if counts["sample"] == 0:
        raise InputError(f"no ray from the bone under {solid_label!r} left the solid by its articular surface "
                         f"within {max_distance:g} mm ({category_text(counts)})",
                         hint="raise max_mm or wall_angle_deg, or check the orientation of the bone")
    refuse_coincident(rays.thickness, cartilage=solid_label, bone=bone_label)
    past_end = 0.0
    if not bone_closed:
        past_end = area_past_bone_end(solid_vertices, faces, bone_vertices, bone_faces, reach=max_distance,
                                      beyond=_rim_reach(rays.thickness, footprint, bone_faces),
                                      face_areas=solid_face_areas)
    return ClosedSolidThickness(rays, footprint[bone_faces].all(axis=1), float(volume), bool(reoriented), used, raw,
                                vertex_part, part_areas, parts_reversed, past_end, float(solid_face_areas.sum()),
                                footprint_area, bone_side_area, part_share)


def _part_by_part(origins, directions, solid_vertices, faces, labels, wall_normals, bone_vertices, bone_faces,
                  **rule) -> SolidThickness:
    """:func:`solid_thickness_along_normals` of a solid in several parts, each part on its own.

    Two parts that touch (femoral and acetabular cartilage exported together, m3 without gap)
    share the surface where they meet: a ray from the femur leaves the one where it enters the
    other, at the same distance, and a whole-solid tracer may report the entry first, so the ray
    read as entering the solid far from the bone: 92 of m3's 8572 rays were off the footprint. Each
    part is therefore traced alone and every bone vertex takes the part it is under (the nearest
    entry, 0 inside). A solid with a cavity (a part wound inwards, inside another) is traced
    whole: its parts are not solids on their own.
    """
    parts = int(labels.max()) + 1 if len(labels) else 0
    whole = dict(bone_vertices=bone_vertices, bone_faces=bone_faces, solid_face_normals=wall_normals, **rule)
    if parts < 2 or np.any(component_volumes(solid_vertices, faces, labels) <= 0):
        return solid_thickness_along_normals(origins, directions, solid_vertices, faces, **whole)
    bone_caster = RayCaster(bone_vertices, bone_faces)
    best = None
    for part in range(parts):
        index = np.flatnonzero(labels == part)
        found = solid_thickness_along_normals(origins, directions, solid_vertices, faces[index],
                                              solid_face_normals=wall_normals[index], bone_vertices=bone_vertices,
                                              bone_faces=bone_faces, bone_caster=bone_caster, **rule)
        first_face = np.where(found.first_face >= 0, index[np.maximum(found.first_face, 0)], -1)
        found = SolidThickness(found.thickness, found.category, found.entry, found.depth_inside, first_face,
                               found.exits_beyond)
        if best is None:
            best = found
            continue
        # Under this part, and not under the one kept so far or under this one nearer to the bone (a
        # footprint ray without an entry started inside its part and left it beyond max_mm: entry 0).
        def entry(result):
            return np.where(result.footprint & np.isnan(result.entry), 0.0, result.entry)

        take = found.footprint & (~best.footprint | (entry(found) < entry(best)))
        best = SolidThickness(*(np.where(take, new, old) for new, old in (
            (found.thickness, best.thickness), (found.category, best.category), (found.entry, best.entry),
            (found.depth_inside, best.depth_inside), (found.first_face, best.first_face),
            (found.exits_beyond, best.exits_beyond))))
    return best


#: The rim of cartilage that ends where the bone does reaches past the bone's border by its side wall
#: and the articular surface curving down to it: this far plus twice the thickness at the footprint's
#: edge (the libhip hips over the footprint's own saved bone: 0 % past it, 2 % at 0 mm).
RIM_REACH_MM = 1.0


def _rim_reach(thickness, footprint, bone_faces):
    """How far past an open bone's border the solid's rim may reach when the bone ends at the rim (mm).

    :data:`RIM_REACH_MM` plus twice the median thickness at the footprint's edge (its vertices that
    share a face with one off it): about 1.1 mm on the libhip hips, whose cartilage thins to nothing;
    the Lenhart model's cartilage, 2-4 mm thick at its border, would get 5-9 mm.
    """
    on = footprint[bone_faces]
    edge = np.zeros(len(footprint), dtype=bool)
    mixed = on.any(axis=1) & ~on.all(axis=1)
    edge[bone_faces[mixed].ravel()] = True
    edge &= footprint & np.isfinite(thickness)
    return RIM_REACH_MM + (2.0 * float(np.median(thickness[edge])) if edge.any() else 0.0)


def area_past_bone_end(solid_vertices, solid_faces, bone_vertices, bone_faces, *, reach, beyond=0.0,
                       face_areas=None) -> float:
    """Area of the solid whose closest bone point, farther than ``beyond`` and within ``reach``, is on the open bone's border.

    A segmentation's bone cut off under the cartilage (a femur cropped through its head) leaves
    part of the cartilage with no bone under it: no ray starts there, so the footprint shrinks and
    the map describes only the rest, with no miss to show for it. The solid's vertices past the
    cut have their closest bone point on the cut's border. A bone cropped far from the cartilage
    (a proximal femur cut at the shaft) has its border out of ``reach``, and a bone that ends where
    the cartilage does (a subchondral patch cut at the footprint's edge) has it within the layer's
    thickness of the rim only (the caller passes that reach as ``beyond``, :func:`_rim_reach`). On
    the libhip m3 hip with its femur cut by a plane through the cartilage at 70 % and 50 % of its
    half length: 13 % and 17 % of the solid's area (footprint 7141 and 6200 rays instead of 8572,
    mean +1.0 % and +2.7 %); m4's cut 2 mm above the cartilage's lowest point: 2 % (8320 rays for
    8499, mean +1.2 %); the whole femur, or a bone ending at the rim (the femur's faces within 0.3 mm
    of the solid, the footprint's own saved bone): 0 (1.7-2.5 % without ``beyond``: the rim).

    Parameters
    ----------
    solid_vertices : (n, 3) float ndarray
    solid_faces : (m, 3) int ndarray
    bone_vertices : (p, 3) float ndarray
    bone_faces : (q, 3) int ndarray
        An open bone surface.
    reach : float
        Solid vertices farther than this from the bone are not counted (mm; the rays' max_mm).
    beyond : float
        Nor are those this near to it (mm).
    face_areas : (m,) float ndarray, optional
        Areas of the solid's faces.

    Returns
    -------
    float
        mm^2: the solid's vertex areas (a third of the adjacent faces') summed over those vertices.

    Examples
    --------
    A 2 mm slab (64 mm^2) over a plate that ends under its middle: the half past the end.

    >>> import trimesh
    >>> slab = trimesh.creation.box(extents=(4, 4, 2)).subdivide().subdivide(); _ = slab.apply_translation((0, 0, 1))
    >>> plate = trimesh.creation.box(extents=(8, 8, 1)).subdivide().subdivide().subdivide()
    >>> _ = plate.apply_translation((-4, 0, -0.5))
    >>> top = plate.faces[plate.face_normals[:, 2] > 0.5]
    >>> round(area_past_bone_end(slab.vertices, slab.faces, plate.vertices, top, reach=10.0), 1)
    33.5
    """
    from cartpipe.geometry.distance_fields import closest_fields

    fields = closest_fields(solid_vertices, bone_vertices, bone_faces)
    past = fields["closest_on_boundary"] & (fields["distance"] <= reach) & (fields["distance"] > beyond)
    if not past.any():
        return 0.0
    return float(vertex_areas(solid_vertices, solid_faces, face_areas)[past].sum())


def articular_face_normals(vertices, faces, bone_vertices, bone_faces, radius_mm, max_gap):
    """Face normals of a closed solid for the side-wall test: at scale over its articular side only.

    Diffusing normals over the whole solid would blend the articular and the bone-facing
    normals (opposite directions) where the cartilage thins out at the rim, and make the
    rim look like a wall. The bone-facing faces (split_solid's rule,
    :func:`cartpipe.geometry.facing.bone_facing_faces`) keep their raw normals.

    Returns
    -------
    (m, 3) float ndarray
        Unit normals.
    """
    facing = bone_facing_faces(vertices, faces, bone_vertices, bone_faces, max_gap=max_gap)
    normals = triangle_normals(vertices, faces)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), np.finfo(float).tiny)
    articular = np.flatnonzero(~facing)
    if len(articular):
        normals[articular] = face_normals_at_scale(vertices, faces[articular], radius_mm)
    return normals


def category_text(counts) -> str:
    """``"side wall 3, no exit 1"``: the non-zero counts of a category dict, for messages."""
    return ", ".join(f"{name.replace('_', ' ')} {count}" for name, count in counts.items() if count)
