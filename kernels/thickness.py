"""``thickness``: cartilage thickness at every vertex of the bone, along the bone normal (Ateshian et al. 1991).

Method: ``docs/methods/thickness.md`` (open surfaces), ``docs/methods/solid-thickness.md``
(a closed cartilage solid) and ``docs/methods/normals-at-scale.md`` (the ray directions);
the algorithms are :mod:`cartpipe.geometry.thickness` and :mod:`cartpipe.geometry.solid_thickness`.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.areas import normal_lengths
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.outward_parts import parts_wound_outwards
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.normals import averaging_operator, tilt_summary
from cartpipe.geometry.solid_thickness import CATEGORY_MEANINGS
from cartpipe.geometry.thickness import closed_solid_thickness, nearest_thickness, open_surface_thickness
from cartpipe.geometry.thickness.checks import refuse_coincident, refuse_identical
from cartpipe.geometry.thickness.open_surface import CATEGORY_MEANINGS as OPEN_SURFACE_CATEGORIES
from cartpipe.geometry.thickness.open_surface import OpenSurfaceThickness
from cartpipe.kernels._support import PIECE_FIELD, describe_part, warn_normal_radius

# Over this mean depth of the bone inside a cartilage solid (over the footprint) the map is warned about (mm).
PENETRATION_WARNED_MM = 0.05
# Over this share of a cartilage solid's area past the end of an open bone, the map is warned about
# (the m3 hip over its femur cut through the head: 15-19 %; over the whole femur: 0).
PAST_BONE_END_WARNED_SHARE = 0.01
# Below this share of a cartilage solid part's bone side (half its area) under the footprint the map is
# warned about: the libhip hips cover 92-95 % (82 % with their cartilage made 4 times as thick), m3 lifted
# 1 mm off its femur 56 % (42 % of the rays lost), its top 30 % lifted 0.8 mm 67 % (mean -6.6 %).
FOOTPRINT_WARNED_SHARE = 0.75

#: Defaults of the parameters added with the closed-solid rule and the normals at scale; filled in
#: for callers that pass the kernel's older parameter set (benchmarks, other kernels' tests).
SCALE_DEFAULTS = {"normal_radius_mm": 1.0, "positions": "auto", "max_gap_mm": 0.5, "wall_angle_deg": 60.0}
#: Shares of the footprint's rays meeting the cartilage only beyond max_mm that are warned about and refused.
BEYOND_WARNED_SHARE, BEYOND_REFUSED_SHARE = 0.01, 0.5


@kernel(
    "thickness",
    pops=[
        Input("cartilage", description="articular cartilage surface (normals pointing away from the bone), "
                                       "or the closed cartilage solid of a segmentation"),
        Input("bone", description="subchondral bone surface, normals pointing towards the cartilage"),
    ],
    pushes=[
        Output("cartilage", like="cartilage", adds_fields=("thickness",), fields_when={"from": "cartilage"},
               description="the cartilage; with from: cartilage it carries `thickness` (mm, NaN = miss)"),
        Output("bone", like="bone", adds_fields=("thickness",), fields_when={"from": "bone"},
               description="the bone (under a closed solid: the bone faces under its footprint); with "
                           "from: bone (default) it carries `thickness` (mm, NaN = miss); under a solid of "
                           "several parts, also the face field `pair` (the part each face measures)"),
        Output("thickness_miss_fraction", unit="%",
               description="share of the rays under the cartilage footprint that gave no thickness"),
        Output("thickness_rays", unit="count", description="rays under the cartilage footprint"),
    ],
    params=[
        Param("from", str, "bone", description="surface whose vertices are measured", choices=("bone", "cartilage")),
        Param("method", str, "ray", description="ray: along the normal (Ateshian 1991); nearest: closest point",
              choices=("ray", "nearest")),
        Param("max_mm", float, 10.0, unit="mm",
              description="a ray meeting the other surface only farther than this (over its vertex), or not "
                          "leaving a closed solid within it, is a miss (NaN); such rays (open surfaces or a solid) "
                          "are warned about over 1 % and stop the step over half",
              min=0, exclusive_min=True),
        Param("normals", str, "as_is",
              description="as_is: trust the orientation (refuse an inverted one); flip: reverse it; "
                          "auto: reverse the components whose rays hit only backwards, with a warning",
              choices=("as_is", "flip", "auto")),
        Param("normal_radius_mm", float, SCALE_DEFAULTS["normal_radius_mm"], unit="mm", min=0,
              description="ray directions are the surface normals within this radius (0: each vertex's "
                          "own faces, which follow the scanner noise); warned about above 1/16 of a part's size"),
        Param("positions", str, SCALE_DEFAULTS["positions"], choices=("auto", "as_is", "at_scale"),
              description="at_scale: ray ends on both surfaces at normal_radius_mm too (removes scanner noise); "
                          "auto: at_scale for open scans, as_is for a closed solid"),
        Param("max_gap_mm", float, SCALE_DEFAULTS["max_gap_mm"], unit="mm", min=0,
              description="closed solid only: largest gap between bone and solid still under the footprint"),
        Param("wall_angle_deg", float, SCALE_DEFAULTS["wall_angle_deg"], unit="deg", min=0, max=90,
              description="a ray leaving a closed solid, or meeting an open surface, through a face steeper "
                          "than this to it (normals at normal_radius_mm) meets a side wall: a miss (90: never)"),
    ],
)
def thickness(ctx, cartilage, bone, **params):
    """Cartilage thickness at every vertex of the bone, along the bone normal at ``normal_radius_mm``.

    From every bone vertex under the cartilage (``from: bone``; ``from: cartilage`` casts from the
    cartilage down its inverted normal, ``method: nearest`` takes the nearest point instead) the
    distance to the cartilage surface, or, for a closed cartilage solid (a segmentation), the
    length of the ray inside the solid; the bone faces under the solid are pushed with the map.
    A ray that is not a thickness (it leaves through a side wall, crosses the bone, starts on the
    cartilage, hits behind) is NaN, never 0; every category is counted in the step notes, and
    ``thickness_miss_fraction`` is the share of the footprint's rays that missed. Swapped,
    identical or interpenetrating inputs and inverted normals stop with exit 2 (``normals``
    sets the orientation policy).

    The measured mesh gets the vertex field ``thickness`` (mm). The stack keeps its order
    (cartilage, then bone), so with ``from: cartilage`` put ``swap`` before ``thickness_stats``.
    """
    params = {**SCALE_DEFAULTS, **params}
    try:
        refuse_identical(cartilage.vertices, bone.vertices, cartilage=cartilage.label, bone=bone.label)
        bone = _bone_wound_outwards(ctx, bone)
        if cartilage.edge_report.closed:
            if params["from"] == "bone" and params["method"] == "ray":
                return _solid(ctx, cartilage, bone, params)
            raise KernelError(
                f"the cartilage {cartilage.label!r} is a closed solid: `from: cartilage` and `method: nearest` need "
                "its articular surface alone (the nearest point of a solid lying on the bone is on its bone side)",
                hint="put `split_solid` before `thickness`, or keep the defaults (rays from the bone)")
        source, measured, target = (("bone", bone, cartilage) if params["from"] == "bone"
                                    else ("cartilage", cartilage, bone))
        max_mm = params["max_mm"]
        if params["method"] == "nearest":
            values, _ = nearest_thickness(measured.vertices, target.vertices, target.faces, max_distance=max_mm)
            n_rays, n_misses = measured.n_vertices, int(np.isnan(values).sum())
            part_field = None
            ctx.note(method="nearest")
        else:
            values, n_rays, n_misses, part_field = _open(ctx, source, measured, target, params)
        ctx.note(rays=n_rays, misses=n_misses, measured=source, max_mm=max_mm)
        if n_rays == 0 or n_misses == n_rays:
            raise KernelError(
                f"no ray from the {source} reached the other surface within {max_mm:g} mm",
                hint="check that the two meshes are registered (same frame, same units) or raise max_mm")
        refuse_coincident(values, cartilage=cartilage.label, bone=bone.label)
    except InputError as exc:
        raise KernelError(str(exc), hint=exc.hint) from None
    parts = None if part_field is None else {"pair": part_field}
    measured = measured.with_fields(vertex={"thickness": values}, face=parts,
                                    step=f"thickness ({params['method']} from {source})")
    return ((cartilage, measured) if source == "bone" else (measured, bone)) + (100.0 * n_misses / n_rays, n_rays)


def _bone_wound_outwards(ctx, bone):
    """The bone, or, when it is a closed surface wound inwards (its normals into the bone), the bone reversed.

    A closed bone knows its outside (its enclosed volume is positive when wound outwards), so an
    inside-out export is not a reason to stop: before, the rays went into the bone and the step
    stopped blaming interpenetration or suggesting a `normals` param that no pipeline sets.
    """
    report = bone.edge_report
    if not report.closed or report.inconsistent_edges:
        return bone
    volume = bone.fact("enclosed_volume", lambda: enclosed_volume(bone.vertices, bone.faces))
    if volume < 0 and bone.face_labels.max() == 0:
        faces, reversed_parts = np.ascontiguousarray(bone.faces[:, ::-1]), 1
    else:  # part by part (a femur and a patella in one file), a marrow cavity left as it is
        faces, reversed_parts = parts_wound_outwards(bone.vertices, bone.faces, bone.face_labels, 1.0)
    if not reversed_parts:
        return bone
    which = "it is" if bone.face_labels.max() == 0 else f"{reversed_parts} of its {bone.face_labels.max() + 1} parts are"
    ctx.warn(f"the bone {bone.label!r} is a closed surface and {which} wound inwards (normals into the bone): "
             "those faces were reversed")
    return bone.replace(faces=faces, step=f"faces reversed ({reversed_parts} part(s) wound inwards)")


def _operator(mesh):
    """The mesh's averaging operator for normals at scale, from its cached edge table.

    Not kept as a mesh fact: no other step uses it (every pipeline has one thickness step), and
    kept it would hold ~21 MB per 150k-vertex surface (its float64 and float32 matrices) on the
    stack until the run ends (about 40-100 MB of peak RSS at 2 x 300k faces, at the saves).
    """
    return averaging_operator(mesh.vertices, mesh.faces, mesh.edge_table[1])


def _face_areas(mesh):
    """The mesh's face areas from its cached cross products: ``triangle_areas`` is their length / 2, bit for bit."""
    def compute():
        areas = normal_lengths(mesh.face_normal_vectors) / 2.0
        areas.flags.writeable = False
        return areas

    return mesh.fact("face_areas", compute)


def _open(ctx, source, measured, target, params):
    radius = params["normal_radius_mm"]
    warn_normal_radius(ctx, radius, measured, target)
    pairs = _pairs(measured, target)
    result = _open_surface(source, measured, target, params) if pairs is None else \
        _pair_by_pair(source, measured, target, params, pairs)
    if result.reversed_message:
        ctx.warn(result.reversed_message)
    counts = result.counts
    part_field = _parts_measured(measured, target, result.hit_face)
    ctx.note(method="ray", **counts,
             categories={name: OPEN_SURFACE_CATEGORIES[name] for name, count in counts.items() if count},
             components_reversed=result.components_reversed, normal_radius_mm=radius,
             normal_tilt_deg=tilt_summary(result.directions, result.raw_directions, result.footprint),
             positions="at_scale" if params["positions"] in ("auto", "at_scale") else "as_is")
    _refuse_or_warn_beyond(ctx, counts["beyond_max_mm"], result.n_rays, params["max_mm"],
                           "meet the cartilage only beyond")
    return result.thickness, result.n_rays, result.n_misses, part_field


def _open_surface(source, measured, target, params):
    radius = params["normal_radius_mm"]
    operators = (lambda: _operator(measured), lambda: _operator(target)) if radius > 0 else (None, None)
    return open_surface_thickness(
        measured.vertices, measured.faces, target.vertices, target.faces, measured=source,
        max_distance=params["max_mm"], normals=params["normals"], normal_radius_mm=radius,
        positions=params["positions"], wall_angle_deg=params["wall_angle_deg"], operators=operators,
        face_normals=measured.face_normal_vectors, face_areas=_face_areas(measured), edge_table=measured.edge_table,
        labels=(measured.label, target.label))


def _pairs(measured, target):
    """The pairs of parts of ``pair_parts`` on both surfaces, when there are several; else None."""
    if not all("pair" in mesh.face_fields for mesh in (measured, target)):
        return None
    pairs = np.unique(np.asarray(measured.face_fields["pair"]))
    return pairs if len(pairs) > 1 else None


def _pair_by_pair(source, measured, target, params, pairs):
    """Each part measured against its own partner only, as one result over the whole measured surface.

    A ray from one bone part must not read the cartilage of another pair: two patellae 25.7 mm
    apart in one file read a mean of 2.602 mm and a maximum of 9.997 (each alone: 2.075 and
    4.012), the bone's side facing the other cartilage.
    """
    n = measured.n_vertices
    thickness, footprint, hit_face = np.full(n, np.nan), np.zeros(n, dtype=bool), np.full(n, -1, dtype=np.int64)
    directions, raw_directions = np.zeros((n, 3)), np.zeros((n, 3))
    counts, reversed_parts, messages = {}, 0, []
    for pair in pairs:
        in_pair = np.asarray(target.face_fields["pair"]) == pair
        part, vertex_index = measured.submesh(np.asarray(measured.face_fields["pair"]) == pair,
                                              step=f"thickness: pair {pair + 1}", return_vertex_index=True)
        other = target.submesh(in_pair, step=f"thickness: pair {pair + 1}")
        found = _open_surface(source, part, other, params)
        thickness[vertex_index], footprint[vertex_index] = found.thickness, found.footprint
        directions[vertex_index], raw_directions[vertex_index] = found.directions, found.raw_directions
        hit_face[vertex_index] = np.where(found.hit_face >= 0, np.flatnonzero(in_pair)[np.maximum(found.hit_face, 0)],
                                          -1)
        for name, count in found.counts.items():
            counts[name] = counts.get(name, 0) + count
        reversed_parts += found.components_reversed
        if found.reversed_message:
            messages.append(f"pair {pair + 1}: {found.reversed_message}")
    return OpenSurfaceThickness(thickness, footprint, counts, reversed_parts, "; ".join(messages) or None,
                                directions, raw_directions, hit_face)


def _refuse_or_warn_beyond(ctx, beyond, n_rays, max_mm, what):
    """Rays of the footprint cut short by max_mm: warned about over 1 %, refused over half.

    The map would lack its thickest part, or over half the footprint be only the thinnest
    part of the layer (a max_mm below the cartilage's thickness, or files 10 times too large).
    """
    if beyond > BEYOND_REFUSED_SHARE * n_rays:
        raise KernelError(f"{beyond} of the {n_rays} rays under the cartilage ({100 * beyond / n_rays:.0f} %) "
                          f"{what} max_mm = {max_mm:g} mm: over most of its footprint the layer is thicker than "
                          "max_mm, so the map would show its thinnest part only",
                          hint="check the files' units (--set units=mm, cm or m as they are: a layer 10 times "
                               "too thick is a unit), or raise max_mm above the cartilage's thickness")
    if beyond > BEYOND_WARNED_SHARE * n_rays:
        ctx.warn(f"{beyond} rays ({100 * beyond / n_rays:.1f} %) {what} max_mm = {max_mm:g} mm and are "
                 "misses: the map lacks its thickest part (raise max_mm)")


def _parts_measured(measured, target, hit_face):
    """The face field ``pair`` of the map: which part of the other surface each face's rays meet.

    For thickness_stats' per-part table when the other surface is in several pieces (drop_debris's
    face field) and the measured one carries no pairing of its own (pair_parts'): e.g. the two
    tibial plateaus over one closed tibia. None otherwise.
    """
    pieces = target.face_fields.get(PIECE_FIELD)
    if "pair" in measured.face_fields or pieces is None or not np.any(pieces):
        return None
    vertex_part = np.where(hit_face >= 0, np.asarray(pieces)[np.maximum(hit_face, 0)], -1)
    return vertex_part[measured.faces].max(axis=1).astype(np.int64)


def _solid(ctx, solid, bone, params):
    """Thickness of a closed cartilage solid from the bone vertices under its footprint."""
    radius = params["normal_radius_mm"]
    warn_normal_radius(ctx, radius, solid)
    result = closed_solid_thickness(
        solid.vertices, solid.faces, bone.vertices, bone.faces, solid_report=solid.edge_report,
        bone_closed=bone.edge_report.closed, max_distance=params["max_mm"], max_gap=params["max_gap_mm"],
        wall_angle_deg=params["wall_angle_deg"], normal_radius_mm=radius,
        positions="at_scale" if params["positions"] == "at_scale" else "as_is", flip=params["normals"] == "flip",
        bone_operator=_operator(bone) if radius > 0 else None, bone_face_areas=bone.face_areas,
        solid_face_labels=solid.face_labels, labels=(solid.label, bone.label))
    rays, footprint, face_mask = result.rays, result.rays.footprint, result.bone_face_mask
    counts = rays.counts()
    _refuse_or_warn_beyond(ctx, int(np.count_nonzero(rays.exits_beyond & footprint)), result.n_rays,
                           params["max_mm"], "leave the cartilage solid only beyond")
    depth = np.nan_to_num(rays.depth_inside[footprint], nan=0.0)
    if depth.size and depth.mean() > PENETRATION_WARNED_MM:
        # Below the refusal (max_gap_mm), a bone sunk into the solid over the whole footprint still
        # takes its depth off every ray: the real hips overlap their bone by a mean 0.01-0.03 mm.
        ctx.warn(f"the bone {bone.label!r} lies inside the cartilage solid at {100 * np.mean(depth > 0):.0f} % of "
                 f"the footprint, a mean {depth.mean():.3f} mm deep (max {depth.max():.3f}): thickness is measured "
                 "from the bone surface, so the map reads that much less than the solid's own bone side would "
                 "give; check the registration or the bone/cartilage label boundary of the segmentation")
    covered = result.footprint_area / max(result.bone_side_area, np.finfo(float).tiny)
    shares = result.part_footprint_share
    worst = int(np.nanargmin(shares)) if shares is not None and np.isfinite(shares).any() else None
    if worst is not None and shares[worst] < FOOTPRINT_WARNED_SHARE:
        what = (describe_part(solid, solid.face_labels, worst) if len(shares) > 1
                else f"the cartilage solid {solid.label!r}")
        ctx.warn(f"the bone {bone.label!r} lies under only {100 * shares[worst]:.0f} % of the bone side of {what} "
                 f"(taken as half its area): the rest is farther than max_gap_mm = {params['max_gap_mm']:g} mm from "
                 "the bone, so the map lacks it; check the registration, or raise max_gap_mm if the segmentation "
                 "leaves a gap between bone and cartilage")
    past_end_share = result.area_past_bone_end / max(result.solid_area, np.finfo(float).tiny)
    if past_end_share > PAST_BONE_END_WARNED_SHARE:
        ctx.warn(f"{100 * past_end_share:.0f} % of the cartilage solid {solid.label!r} ({result.area_past_bone_end:.4g} "
                 f"mm^2) lies past the end of the bone {bone.label!r} (its closest bone point is on the bone's cut "
                 "border): no ray starts there, so the map covers only the cartilage over the bone; give the "
                 "whole bone (the segmentation's bone, not cropped under the cartilage)")
    if result.reoriented:
        ctx.note(solid_reoriented=True)
    if result.parts_reversed:
        ctx.warn(f"{result.parts_reversed} part(s) of the cartilage solid {solid.label!r} were wound inwards, "
                 "unlike the rest: their faces were reversed")
    for part in result.lonely_parts:
        ctx.warn(f"{describe_part(solid, solid.face_labels, part)} has no bone vertex of {bone.label!r} under it: not measured "
                 "(a part of another joint surface, or a bone missing from the file)")
    fields = {}
    if len(result.part_areas) > 1:
        # Which part each bone face measures, for thickness_stats' per-part table (as pair_parts' pairs).
        vertex_part = np.where(footprint, result.vertex_part, -1)
        fields = {"pair": vertex_part[bone.faces].max(axis=1)}
    pushed = bone.with_fields(vertex={"thickness": rays.thickness}, face=fields or None).submesh(
        face_mask, step="thickness (ray from the bone under a closed solid)")
    ctx.note(method="ray", measured="bone", solid=True, max_mm=params["max_mm"], rays=result.n_rays,
             misses=result.n_misses, rays_by_category={k: v for k, v in counts.items() if v},
             categories={k: CATEGORY_MEANINGS[k] for k, v in counts.items() if v}, normal_radius_mm=radius,
             normal_tilt_deg=tilt_summary(result.directions, result.raw_directions, footprint),
             positions=params["positions"], bone_inside_solid=int(np.isfinite(rays.depth_inside[footprint]).sum()),
             footprint_vertices_dropped=int(footprint.sum() - np.unique(bone.faces[face_mask]).size),
             solid_volume_mm3=result.solid_volume, solid_parts=len(result.part_areas),
             solid_area_past_bone_end_mm2=result.area_past_bone_end,
             footprint_share_of_bone_side=round(covered, 4))
    return solid, pushed, 100.0 * result.n_misses / result.n_rays, result.n_rays
