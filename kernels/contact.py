"""``contact``: contact area between two opposing cartilage surfaces (Grabner et al. 2007, 3.8, Fig. 9).

Method: ``docs/methods/contact.md``; the algorithm is :mod:`cartpipe.geometry.contact`
(facing rule for closed solids: :func:`cartpipe.geometry.facing.facing_faces`).
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.contact import (DEFAULT_EPS1_MM, DEFAULT_EPS2_MM, METHODS, ContactResult, contact_against,
                                       facing_side, outward_faces)
from cartpipe.geometry.areas import normal_lengths
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.normals import averaging_operator
from cartpipe.geometry.vertex_geometry import vertex_areas
from cartpipe.kernels._support import describe_part, warn_normal_radius

#: Default reach of the facing rule for closed solids (see :func:`cartpipe.geometry.facing.facing_faces`).
DEFAULT_FACING_GAP_MM = 2.0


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
        Output("contact_centroid_x", ratio=False, unit="mm", description="x of the contact region's area centroid on A"),
        Output("contact_centroid_y", ratio=False, unit="mm", description="y of the contact region's area centroid on A"),
        Output("contact_centroid_z", ratio=False, unit="mm", description="z of the contact region's area centroid on A"),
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
                          "(0, default: each face's own normal; at 1 mm a solid's sharp rim starts to face; warned "
                          "about above 1/16 of a part's size)"),
    ],
)
def contact(ctx, surface_a, surface_b, *, eps1_mm, eps2_mm, both, method, facing_gap_mm, normal_radius_mm=0.0):
    """Contact area between two opposing cartilage surfaces in their loaded relative pose.

    The part of A whose signed gap to B lies in ``(-eps2_mm, eps1_mm)`` and whose closest point
    on B is not on B's border (Winkler's elastic foundation: the contact area under load),
    sub-triangle accurate (``method: clip``) or by whole triangles (``triangle``, the paper).
    Closed solids take part with their side facing the other surface. Pushes B, then A with
    ``gap``, ``in_contact`` and ``overlap`` (the Fig. 12 map), then the area, its share of A
    (Table 3), the overlaps and the centroid (with ``both: true`` also B against A); warns when
    no contact is found, when A penetrates B deeper than eps2 or when the normals do not oppose, and
    stops (exit 2) when almost none oppose where the surfaces are close (one of them inside out).
    """
    if eps1_mm == 0 and eps2_mm == 0:
        raise KernelError("eps1_mm and eps2_mm are both 0: no point can be in contact",
                          hint="Grabner et al. use eps1_mm: 0.01 and eps2_mm: 1.0")
    warn_normal_radius(ctx, normal_radius_mm, surface_a, surface_b)
    try:
        (a, role_a, faces_a), (b, role_b, faces_b) = (_side(ctx, mesh, role) for mesh, role in
                                                      ((surface_a, "surface_a"), (surface_b, "surface_b")))
        facing = {"behind": eps2_mm, "reach": max(facing_gap_mm, eps1_mm), "normal_radius_mm": normal_radius_mm}
        sides = [(a, role_a, faces_a, _facing(ctx, a, role_a, faces_a, b, faces_b, facing)),
                 (b, role_b, faces_b, _facing(ctx, b, role_b, faces_b, a, faces_a, facing))]
        ctx.note(eps1_mm=eps1_mm, eps2_mm=eps2_mm, method=method)
        settings = f"eps1 {eps1_mm:g} mm, eps2 {eps2_mm:g} mm, {method}"
        result_a, fraction_a = _one_side(ctx, sides[0], sides[1], eps1_mm, eps2_mm, method)
        pushed_a = surface_a.with_fields(vertex=_contact_fields(result_a), step=f"contact ({settings})")
        area_b = fraction_b = float("nan")
        pushed_b = surface_b
        if both:
            result_b, fraction_b = _one_side(ctx, sides[1], sides[0], eps1_mm, eps2_mm, method)
            area_b = result_b.region.area
            pushed_b = surface_b.with_fields(vertex=_contact_fields(result_b),
                                             step=f"contact against {surface_a.label} ({settings})")
    except InputError as exc:
        raise KernelError(str(exc), hint=exc.hint) from None
    region = result_a.region
    return (pushed_b, pushed_a, region.area, fraction_a, region.max_overlap, region.mean_overlap,
            *(float(x) for x in region.centroid), area_b, fraction_b)


def _side(ctx, mesh, role):
    """The mesh, its role and its faces wound outwards; warns about non-manifold edges."""
    edges = mesh.edge_report
    volume = mesh.fact("enclosed_volume", lambda: enclosed_volume(mesh.vertices, mesh.faces)) if edges.closed else None
    faces, reoriented = outward_faces(mesh.vertices, mesh.faces, edges, what=f"{role} {mesh.label!r}", volume=volume)
    if edges.nonmanifold_edges:
        ctx.warn(f"{role} {mesh.label!r} has {edges.nonmanifold_edges} non-manifold edges")
    if reoriented:
        ctx.note(**{f"{role}_reoriented": True})
    return mesh, role, faces


#: Below this share of opposed normals where the surfaces are close, one of them is inside out: the step stops
#: (warned about below a half).
OPPOSED_REFUSED_SHARE = 0.1
#: A closed solid with more than this share of its facing area inside the other solid beyond eps2 is warned about.
DEEP_SHARE = 0.05


def _facing(ctx, mesh, role, faces, other, other_faces, facing):
    """The faces of ``mesh`` that take part (all of an open scan); notes a closed solid's facing side."""
    closed = mesh.edge_report.closed
    facts = _facts(mesh, faces) if closed else {}
    if closed and facing["normal_radius_mm"] > 0:  # the same operator (and fact) as thickness's normals at scale
        facts["operator"] = mesh.fact("averaging_operator",
                                      lambda: averaging_operator(mesh.vertices, mesh.faces, mesh.edge_table[1]))
    side = facing_side(mesh.vertices, faces, closed, other.vertices, other_faces, **facing, **facts,
                       what=f"{role} {mesh.label!r}")
    if side.closed:
        ctx.note(**{f"{role}_closed": True, f"{role}_facing_faces": int(side.mask.sum()),
                    f"{role}_facing_area_mm2": side.facing_area})
        if side.normal_tilt_deg:
            ctx.note(**{f"{role}_facing_normal_tilt_deg": side.normal_tilt_deg})
        ctx.note(**{f"{role}_area_inside_other_beyond_eps2_mm2": side.deep_area})
        if side.deep_area > DEEP_SHARE * max(side.facing_area, np.finfo(float).tiny):
            ctx.warn(f"{role} {mesh.label!r}: {side.deep_area:.4g} mm^2 of it lie inside {other.label!r} deeper than "
                     f"eps2 = {facing['behind']:g} mm (not counted as contact; the facing side is "
                     f"{side.facing_area:.4g} mm^2): the solids interpenetrate; check the pose (transform_a/_b: "
                     "their translation is read in mm), or raise eps2_mm if the cartilage deforms that much")
    return side.mask


def _one_side(ctx, side, other_side, eps1_mm, eps2_mm, method):
    """Measure one side against the other; note and warn about what it finds."""
    (mesh, role, faces, mask), (other, _, other_faces, other_mask) = side, other_side
    whole = faces is mesh.faces and mask.all()
    result = contact_against(mesh.vertices, faces, mask, other.vertices, other_faces, other_mask, eps1=eps1_mm,
                             eps2=eps2_mm, method=method, other_edges=other.edge_report, **_facts(mesh, faces),
                             vertex_normals=mesh.vertex_normals if whole else None,
                             names=(f"{role} {mesh.label!r}", f"{other.label!r}"))
    region = result.region
    smallest_gap = float(np.min(np.abs(result.gap), initial=np.inf, where=np.isfinite(result.gap)))
    ctx.note(**{
        f"{role}_area_mm2": region.surface_area,
        f"{role}_vertices_in_contact": int(result.in_contact.sum()),
        f"{role}_vertices_past_border": int(result.past_border.sum()),
        f"{role}_faces_whole": region.full_faces,
        f"{role}_faces_clipped" if method == "clip" else f"{role}_faces_counted": region.clipped_faces,
        f"{role}_faces_split": region.split_faces,
        f"{role}_smallest_abs_gap_mm": smallest_gap,
        f"{role}_vertices_beside_not_behind": result.beside_vertices,
        f"{role}_normals_opposed_fraction": result.opposed_fraction,
        f"{role}_triangulation_sag_mm": result.triangulation_sag,
        f"{role}_seconds": {stage: round(t, 3) for stage, t in result.seconds.items()},
    })
    if region.split_capped:
        ctx.warn(f"{role} {mesh.label!r}: more triangles needed exact sub-triangle gaps than the memory bound "
                 "allows (their chord sags are comparable to eps1): the area depends on the triangulation there; "
                 "remesh finer or raise eps1_mm")
    if result.triangulation_sag > eps1_mm and region.mean_overlap < result.triangulation_sag:
        # Surfaces that overlap by more than the sags (the Lenhart knee: mean 0.18 mm for sags of 0.012;
        # the synthetic spheres) have their contact's extent set by the overlap, and a remesh barely moves it.
        sag = f"{result.triangulation_sag:.2g}"
        ctx.warn(f"{role} {mesh.label!r}: the surfaces touch rather than overlap (mean overlap "
                 f"{region.mean_overlap:.2g} mm) and the two meshes' triangles lie {sag} mm (median chord sag) off "
                 f"the smooth surfaces there, more than eps1 = {eps1_mm:g} mm, so the contact area depends on the "
                 "triangulation (a remesh of the same libhip hip surfaces moved it by 20 %); mesh the contact zone "
                 f"finer, or also report it at eps1_mm = {sag}")
    if region.area == 0:
        ctx.warn(f"{role} {mesh.label!r}: no contact found (smallest |gap| {smallest_gap:.4g} mm, "
                 f"eps1 {eps1_mm:g} mm); are the surfaces in their loaded pose?")
    if result.too_deep_vertices:
        ctx.warn(f"{role} {mesh.label!r}: {result.too_deep_vertices} vertices overlap the other surface by "
                 f"eps2 = {eps2_mm:g} mm or more (deepest {result.deepest_overlap:.3g} mm); they are not counted "
                 "as contact: check the registration, or raise eps2_mm if the cartilage deforms that much")
    _refuse_a_part_inside_out(ctx, mesh, other, result)
    if result.opposed_fraction < OPPOSED_REFUSED_SHARE:
        # One surface is inside out: its overlaps read as gaps and its gaps as overlaps (the synthetic
        # pair gave 13.7 mm^2 instead of 257.0 with exit 0): 0 % opposed. The hip pairs oppose at 100 %,
        # the Lenhart patella against the femoral cartilage at 50 % (rim vertices whose closest point is
        # on a far part of the femoral cartilage), so only the clear case stops.
        raise KernelError(
            f"{role} {mesh.label!r}: where the surfaces are close, {100 * (1 - result.opposed_fraction):.0f} % of its "
            f"normals point the same way as {other.label!r}'s: one of the two is inside out, so its overlaps would "
            "read as gaps", hint="each surface's normals must point towards the other: re-export the one whose "
                                 "normals point away from the joint with its faces reversed (MeshLab: Invert Faces "
                                 "Orientation)")
    if result.opposed_fraction < 0.5:
        ctx.warn(f"{role} {mesh.label!r}: where the surfaces are close, {100 * (1 - result.opposed_fraction):.0f} % "
                 "of its normals point the same way as the other surface's: each surface's normals must point "
                 "towards the other, or overlaps are read as gaps")
    return result, 100.0 * region.area / region.surface_area


#: A part of a surface with less of its area (mm^2) near and in front of the other surface than this is not
#: judged on its own: the inverted Lenhart plateau has 187 mm^2 there, the Lenhart patella, which
#: barely touches the femoral cartilage in its pose (10 mm^2 of contact, 50 % opposed pooled), 4-16 mm^2 in
#: any of its parts when split.
PART_OPPOSITION_MIN_AREA_MM2 = 50.0


def _refuse_a_part_inside_out(ctx, mesh, other, result):
    """The opposition rule of :func:`_one_side`, part by part: one part inside out is refused, half so warned.

    Pooled, a tibia with one plateau inside out read 53 % opposed, over the refusal (10 %) and
    the warning (50 %): 102.7 mm^2 for 168.1 with no word. Each part's winding is consistent on
    its own edges, so no edge check sees it either. A part is judged on its vertices in front of
    the other surface (on the side its normal points to), where an inverted part lies.
    """
    if result.opposed_vertices is None or mesh.n_faces == 0:
        return
    labels = mesh.face_labels
    if labels.max() == 0:
        return
    vertex_part = np.full(mesh.n_vertices, -1, dtype=np.int64)
    vertex_part[mesh.faces.ravel()] = np.repeat(labels, 3)
    # On its vertices in front of the other surface only: an inside-out part lies there with its normals
    # along the other's, while a rim that has curled behind the other surface (the Lenhart patella's
    # distal rim: 95 % unopposed, in a part of its own) is no sign of one.
    counted = (result.opposed_vertices >= 0) & result.in_front_of_b
    parts = vertex_part[counted]
    totals = np.bincount(parts, minlength=labels.max() + 1)
    opposed = np.bincount(parts, weights=result.opposed_vertices[counted], minlength=labels.max() + 1)
    area = np.bincount(parts, weights=vertex_areas(mesh.vertices, mesh.faces, mesh.face_areas)[counted],
                       minlength=labels.max() + 1)
    for part in np.flatnonzero(area >= PART_OPPOSITION_MIN_AREA_MM2):
        share = opposed[part] / totals[part]
        what = describe_part(mesh, labels, part)
        if share < OPPOSED_REFUSED_SHARE:
            raise KernelError(
                f"{what}: where it is close to {other.label!r}, {100 * (1 - share):.0f} % of its normals point "
                "the same way as the other surface's: this part is inside out, so its overlaps would read as gaps",
                hint="re-export that part with its faces reversed (MeshLab: Invert Faces Orientation on it), so "
                     "that every part's normals point towards the other surface")
        if share < 0.5:
            ctx.warn(f"{what}: where it is close to {other.label!r}, {100 * (1 - share):.0f} % of its normals "
                     "point the same way as the other surface's: each part's normals must point towards the other "
                     "surface, or overlaps are read as gaps")


def _facts(mesh, faces) -> dict:
    """The mesh's cached face normals and areas, when ``faces`` are its own (not reversed)."""
    if faces is not mesh.faces:
        return {}
    normals = mesh.face_normal_vectors
    # Mesh.face_areas's numbers (half the normals' lengths), taken from the normals at hand, not recomputed.
    areas = mesh.fact("face_areas", lambda: _read_only(normal_lengths(normals) / 2.0))
    return {"face_normals": normals, "face_areas": areas}


def _read_only(array):
    array.flags.writeable = False  # shared through the mesh
    return array


def _contact_fields(result: ContactResult) -> dict:
    overlap = np.where(result.in_contact, -result.gap, np.nan)
    return {"gap": result.gap, "in_contact": result.in_contact, "overlap": overlap}
