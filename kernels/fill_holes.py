"""``fill_holes``: close scan holes with surface-fitted quality patches (Grabner et al. 2007, 3.2).

Method: docs/methods/hole-filling.md (cartpipe.geometry.hole_filling).
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.hole_filling import PLANE_FIT, fill_holes
from cartpipe.geometry.hole_filling.patches import TRIANGLE_MAX_ANGLE_DEG

#: A filled hole larger than this (mm^2) is warned about: scan gaps are a few mm^2 (the synthetic
#: scans' holes, 0.5-1.5 mm across the semi-axes: up to 7 mm^2), a full-thickness lesion cut out of a
#: cartilage scan is not (6 and 10 mm across: 28 and 79 mm^2), and its patch is measured as cartilage.
LARGE_HOLE_MM2 = 10.0
#: ... and larger than this many of the faces around it: a synthetic scan at 1000-2000 faces has gaps of
#: 10-27 mm^2 that are whole faces (about 1 mm^2 each); the Lenhart knee's faces are 0.24 mm^2.
HOLE_FACES_WARNED = 40


def _extend_fields(fields, n_total):
    """Fields padded to ``n_total`` rows: NaN for float fields, zero (of the field's dtype) otherwise."""
    extended = {}
    for name, values in fields.items():
        values = np.asarray(values)
        padding = np.zeros((n_total - len(values),) + values.shape[1:], dtype=values.dtype)
        if np.issubdtype(values.dtype, np.floating):
            padding[...] = np.nan
        extended[name] = np.concatenate([values, padding])
    return extended


@kernel(
    "fill_holes",
    pops=[Input("mesh", description="open scanned surface with holes")],
    pushes=[
        Output("mesh", like="mesh", description="the surface with its holes closed"),
        Output("holes_filled", unit="count", description="holes closed"),
        Output("hole_area_added", unit="mm^2", description="total area of the patches"),
        Output("holes_fallback", unit="count", description="holes closed by the fairing fallback"),
    ],
    params=[
        Param("keep_border", bool, True,
              description="leave the longest boundary loop of each component open (the scan's outer border)"),
        Param("max_perimeter_mm", float, 0.0, unit="mm", min=0,
              description="loops with a longer perimeter stay open; 0 = no limit"),
        Param("max_edges", int, 0, unit="count", min=0,
              description="loops with more boundary edges stay open; 0 = no limit"),
        Param("fit_rings", int, 4, unit="count", min=1, max=20,
              description="rings of vertices around a hole used to fit the local surface"),
        Param("fit_degree", int, 4, min=1, max=6,
              description="highest degree of the height field fitted around a hole (chosen per hole by BIC)"),
        Param("min_angle_deg", float, 30.0, unit="deg", min=0, max=TRIANGLE_MAX_ANGLE_DEG,
              description="smallest angle of new triangles (Grabner 3.2: 30)"),
        Param("max_area_factor", float, 2.0, min=0, exclusive_min=True,
              description="largest new triangle, in mean areas A of the hole's border triangles (Grabner: 2)"),
        Param("warn_area_mm2", float, LARGE_HOLE_MM2, unit="mm^2", min=0,
              description="a filled hole larger than this is warned about (a lesion, not a scan gap?); 0 = never"),
    ],
)
def fill_holes_kernel(ctx, mesh, *, keep_border, max_perimeter_mm, max_edges, fit_rings, fit_degree,
                      min_angle_deg, max_area_factor, warn_area_mm2=LARGE_HOLE_MM2):
    """Close the holes of a scanned surface with patches that continue the surface around them.

    Every boundary loop is a hole except, with ``keep_border``, each component's outer border
    and loops over ``max_perimeter_mm`` or ``max_edges``; a patch has no angle below
    ``min_angle_deg``, no triangle larger than ``max_area_factor`` x A, and meets the mesh edge
    to edge. Holes the surface folds over are closed by a fairing fallback (``holes_fallback``).

    The step report lists every hole (boundary edges, perimeter, added area and triangles,
    method, fit residual, smallest angle, largest area / A) and every loop left open. Patch
    faces carry the face field ``filled_hole`` (hole index, -1 on the input faces); existing
    float vertex/face fields get NaN on new elements. See docs/methods/hole-filling.md.
    """
    report = mesh.edge_report
    try:
        # The mesh's own loops and components, unless fill_holes is about to refuse the mesh.
        known = {} if report.nonmanifold_edges or report.inconsistent_edges else \
            {"loops": mesh.boundary_loops, "face_labels": mesh.face_labels}
        result = fill_holes(mesh.vertices, mesh.faces, keep_border=keep_border,
                            max_perimeter_mm=max_perimeter_mm, max_edges=max_edges, fit_rings=fit_rings,
                            fit_degree=fit_degree, min_angle_deg=min_angle_deg, max_area_factor=max_area_factor,
                            report=report, **known)
    except ValueError as exc:
        raise KernelError(f"mesh {mesh.label!r} cannot be hole-filled: {exc}",
                          hint="run `repair` before fill_holes (it removes non-manifold faces and fixes "
                               "the winding)") from None
    fallback = [h for h in result.holes if h["method"] != PLANE_FIT]
    for hole in fallback:
        ctx.warn(f"hole {hole['hole']} ({hole['boundary_edges']} edges) closed by {hole['method']}: "
                 f"{hole['fallback_reason']}")
    added_area = float(sum(h["added_area_mm2"] for h in result.holes))
    # Over the limit and over HOLE_FACES_WARNED of the mesh's faces there: a coarse mesh's gaps are whole faces.
    large = [h for h in result.holes if warn_area_mm2 > 0
             and h["added_area_mm2"] > max(warn_area_mm2, HOLE_FACES_WARNED * h["border_triangle_area_mm2"])]
    if large:
        sizes = ", ".join(f"{h['added_area_mm2']:.3g} mm^2 (perimeter {h['perimeter_mm']:.3g} mm)" for h in large)
        ctx.warn(f"{mesh.label}: {len(large)} hole(s) larger than {warn_area_mm2:g} mm^2 filled and measured as "
                 f"the surface around them: {sizes}. Scan gaps are a few mm^2; if a hole is a lesion (cartilage "
                 "missing down to the bone, cut out of the scan), the volume and thickness there are not the joint's: "
                 "give a scan that covers the lesion's floor (the exposed bone) instead of a hole")
    ctx.note(holes=result.holes, open_loops=result.open_loops,
             boundary_loops_after=len(result.open_loops))
    ctx.log(f"{mesh.label}: filled {len(result.holes)} holes ({added_area:.3f} mm^2), "
            f"{len(result.open_loops)} loops left open")
    if not result.holes:  # the same vertices and faces: the mesh keeps what it knows about itself
        return (mesh.with_fields(face={"filled_hole": result.face_hole}, step="fill_holes (0 holes)"),
                0, added_area, 0)
    filled = mesh.replace(
        vertices=result.vertices, faces=result.faces,
        vertex_fields=_extend_fields(mesh.vertex_fields, len(result.vertices)),
        face_fields={**_extend_fields(mesh.face_fields, len(result.faces)), "filled_hole": result.face_hole},
        step=f"fill_holes ({len(result.holes)} holes)",
    )
    return filled, len(result.holes), added_area, len(fallback)
