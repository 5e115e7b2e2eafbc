"""``trim_correspondence``: remove the parts of two facing surfaces that do not correspond.

Grabner et al. (2007), Section 3.5 and Fig. 6: (a) where one surface extends past the
other's border, (b) where tissue left at the border makes the layer look thicker than
``d0``, and (c) the part of such tissue below ``d0``: a flap standing steeply on the other
surface at the border. Method: docs/methods/trimming.md and
:func:`cartpipe.geometry.trimming.trim_correspondence`.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.trimming import (CRITERIA, EXTENT, KEPT, NORMAL_RADIUS_MM, THICK, WALL, WALL_ANGLE_DEG,
                                        Correspondence, SurfacesVanished, reindexed_correspondence,
                                        trim_correspondence)
from cartpipe.kernels._support import warn_normal_radius

CORRESPONDENCE_FIELDS = ("distance", "closest_face", "closest_point")
# Criteria (b) and (c) removing more than this share of a surface's footprint stop the run.
MAX_TRIMMED_PERCENT = 20.0


@kernel(
    "trim_correspondence",
    pops=[
        Input("surface", requires_fields=CORRESPONDENCE_FIELDS,
              description="one of two facing surfaces (e.g. cartilage), with `distance` fields"),
        Input("reference", requires_fields=CORRESPONDENCE_FIELDS,
              description="the other surface (e.g. bone, top of the stack), with `distance` fields"),
    ],
    pushes=[
        Output("surface", like="surface", adds_fields=CORRESPONDENCE_FIELDS,
               description="trimmed; fields updated to the trimmed reference"),
        Output("reference", like="reference", adds_fields=CORRESPONDENCE_FIELDS,
               description="trimmed; fields updated to the trimmed surface"),
        Output("faces_trimmed_extent", unit="count",
               description="faces removed from both surfaces for hanging over the other's border"),
        Output("faces_trimmed_d0", unit="count",
               description="faces removed from both surfaces for a border thicker than d0"),
        Output("faces_trimmed_wall", unit="count",
               description="faces removed from both surfaces as a tissue wall at the border, or facing one"),
        Output("surface_trimmed_percent", unit="%",
               description="share of the surface's footprint (after criterion a) that criteria d0 and wall removed"),
        Output("reference_trimmed_percent", unit="%",
               description="share of the reference's footprint (after criterion a) that criteria d0 and wall removed"),
    ],
    params=[
        Param("d0_mm", float, 2.0, description="maximum cartilage thickness at the border",
              unit="mm", min=0.0, exclusive_min=True),
        Param("wall_angle_deg", float, WALL_ANGLE_DEG, unit="deg", min=0.0, max=90.0, exclusive_min=True,
              description="faces at the border steeper than this to the other surface are a tissue wall "
                          "(90: keep walls)"),
        Param("normal_radius_mm", float, NORMAL_RADIUS_MM, unit="mm", min=0.0,
              description="the wall criterion judges normals averaged over this radius, so vertex noise "
                          "finds no walls (0: each face's own normal); warned about above 1/16 of a part's size"),
        Param("d0_everywhere", bool, False,
              description="the paper's d0 rule: peel every border thicker than d0_mm, also where the layer "
                          "is that thick from both sides (false: only tissue diverging from the other surface)"),
        Param("max_trimmed_percent", float, MAX_TRIMMED_PERCENT, unit="%", min=0.0, max=100.0,
              description="stop (exit 2) when criteria d0 and wall remove more than this share of either "
                          "surface (100: allow any)"),
    ],
)
def trim_correspondence_kernel(ctx, surface, reference, *, d0_mm, wall_angle_deg, normal_radius_mm=NORMAL_RADIUS_MM,
                               d0_everywhere=False, max_trimmed_percent=MAX_TRIMMED_PERCENT):
    """Remove what does not correspond between two facing surfaces (Grabner et al. 2007, 3.5).

    Run after ``distance`` and before ``stitch``. Criteria (a) extent, (b) d0 and (c) wall
    remove border pieces of both surfaces (never holes); the ``distance`` fields of both
    outputs describe the trimmed partner. The report gives the faces and area each
    criterion removed, per surface. When (b) and (c) remove more than
    ``max_trimmed_percent`` of either surface's footprint (its area projected onto the
    other), the step fails with the figures rather than measure part of the layer.
    Method: docs/methods/trimming.md.
    """
    meshes = (surface, reference)
    warn_normal_radius(ctx, normal_radius_mm, *meshes)
    try:
        result = trim_correspondence(*_arrays(surface), *_arrays(reference), d0=d0_mm, wall_angle_deg=wall_angle_deg,
                                     normal_radius=normal_radius_mm, d0_everywhere=d0_everywhere,
                                     edge_tables=(surface.edge_table, reference.edge_table),
                                     face_normal_vectors=(surface.face_normal_vectors, reference.face_normal_vectors))
    except SurfacesVanished as exc:
        hint = ("raise d0_mm above the border thickness of this specimen (the thickness the "
                "surfaces have at their rim)" if exc.criterion == THICK
                else "check that both surfaces are in the same frame and units (registration)")
        raise KernelError(exc.message_for(repr(meshes[exc.index].label)), hint=hint) from None
    trimmed, kept = zip(*(mesh.submesh(keep, step="trim_correspondence", return_vertex_index=True)
                          for mesh, keep in zip(meshes, result.keep)))
    outputs = []
    for s, o in ((0, 1), (1, 0)):
        fields = reindexed_correspondence(kept[s], result.correspondence[s], result.keep[o])
        if "closest_on_boundary" in meshes[s].vertex_fields:
            fields["closest_on_boundary"] = result.closest_on_border[s][kept[s]]
        outputs.append(trimmed[s].with_fields(vertex=fields))
    for mesh, removed_by, recomputed in zip(meshes, result.removed_by, result.recomputed):
        removed = np.flatnonzero(removed_by != KEPT)
        areas = np.bincount(removed_by[removed], weights=mesh.face_areas[removed], minlength=len(CRITERIA) + 1)
        counts = np.bincount(removed_by, minlength=len(CRITERIA) + 1)
        facts = {"vertices_recomputed": recomputed}
        for code, name in CRITERIA.items():
            facts[f"faces_trimmed_{name}"] = int(counts[code])
            facts[f"area_trimmed_{name}_mm2"] = float(areas[code])
        ctx.note(**{f"{mesh.label}_{key}": value for key, value in facts.items()})
        if len(removed):
            ctx.log(f"{mesh.label}: removed " + ", ".join(
                f"{areas[code]:.3g} mm^2 by {name}" for code, name in CRITERIA.items()))
    shares = result.trimmed_share()
    ctx.note(d0_passes=result.passes, **{f"{mesh.label}_trimmed_percent": share for mesh, share in zip(meshes, shares)})
    _check_trimmed_share(meshes, result, shares, max_trimmed_percent, d0_mm, d0_everywhere)
    return (*outputs, sum(result.removed(EXTENT)), sum(result.removed(THICK)), sum(result.removed(WALL)), *shares)


def _arrays(mesh):
    """Vertices, faces and the ``distance`` kernel's fields of ``mesh``."""
    fields = mesh.vertex_fields
    return mesh.vertices, mesh.faces, Correspondence(*(np.asarray(fields[name], dtype=dtype) for name, dtype in zip(
        CORRESPONDENCE_FIELDS, (np.float64, np.int64, np.float64))))


def _check_trimmed_share(meshes, result, shares, limit, d0_mm, d0_everywhere):
    """KernelError when criteria (b) and (c) took more than ``limit`` percent of either surface."""
    over = [f"{share:.0f} % of {mesh.label!r}" for mesh, share in zip(meshes, shares) if share > limit]
    if not over:
        return
    by = []
    for code, name in ((THICK, "d0"), (WALL, "wall")):
        taken = [float(fp[rb == code].sum()) for rb, fp in zip(result.removed_by, result.footprint)]
        if any(taken):
            by.append(f"{name} " + " / ".join(f"{a:.0f}" for a in taken) + " mm^2")
    if d0_everywhere and result.removed(THICK) != (0, 0):
        hint = (f"the rim is thicker than d0_mm = {d0_mm:g} mm: raise d0_mm or drop d0_everywhere; "
                f"or set max_trimmed_percent=100 to accept this trimming")
    else:
        hint = ("check the scans for noise (denoise_iterations) and try a larger normal_radius_mm; "
                "or set max_trimmed_percent=100 to accept this trimming")
    raise KernelError(f"trimming criteria d0 and wall removed {' and '.join(over)} (limit {limit:g} %; "
                      f"footprint removed of {meshes[0].label} / {meshes[1].label}: {', '.join(by)}): the "
                      f"result would measure only part of the layer", hint=hint)
