"""``repair``: the documented clean-up of a dirty scan (duplicates, slivers, non-manifold edges, winding).

Method: docs/methods/repair.md; the clean-up is :func:`cartpipe.geometry.mesh_repair.repair_mesh`.
"""

from __future__ import annotations

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.diagnose import diagnose
from cartpipe.geometry.mesh_repair import INSTALL_HINT, repair_mesh, unmerged_border_vertices

REPAIR_COUNTS = ("duplicate_vertices", "degenerate_faces", "duplicate_faces", "nonmanifold_edges",
                 "inconsistent_edges", "unreferenced_vertices")


@kernel(
    "repair",
    pops=[Input("mesh")],
    pushes=[Output("mesh", like="mesh")],
    params=[Param("merge_tolerance_mm", float, 1e-6, unit="mm", min=0,
                  description="merge vertices closer than this")],
)
def repair(ctx, mesh, *, merge_tolerance_mm):
    """Clean a dirty scan: merge duplicate vertices, remove zero-area, duplicate and non-manifold faces, fix winding.

    Put it right after ``load``; the step report gives every count it fixes (``before`` and
    ``after``). Vertex and face fields do not survive. Method: docs/methods/repair.md.

    Needs pymeshlab, an optional dependency: ``pip install 'cartpipe[repair]'``.
    """
    before = diagnose(mesh.vertices, mesh.faces)
    try:
        vertices, faces = repair_mesh(mesh.vertices, mesh.faces, merge_tolerance_mm)
    except ImportError:
        raise KernelError("the repair kernel needs pymeshlab, which is not installed", hint=INSTALL_HINT) from None
    if len(faces) == 0:
        raise KernelError(f"mesh {mesh.label!r} has no faces left after repair",
                          hint="the file holds only degenerate or non-manifold faces; check it with `cartpipe inspect`")
    after = diagnose(vertices, faces)
    unmerged, precision = unmerged_border_vertices(vertices, faces, merge_tolerance_mm)
    if unmerged:
        ctx.warn(f"mesh {mesh.label!r}: {unmerged} border vertices lie within {precision:.2g} mm of another (the "
                 f"float32 rounding of coordinates this far from the origin), over merge_tolerance_mm = "
                 f"{merge_tolerance_mm:g}: set merge_tolerance_mm to {precision:.2g} to merge them")
    ctx.note(before={k: before[k] for k in REPAIR_COUNTS}, after={k: after[k] for k in REPAIR_COUNTS},
             faces_removed=before["faces"] - after["faces"])
    if mesh.vertex_fields:
        ctx.warn(f"repair renumbers vertices; dropped fields {', '.join(mesh.vertex_fields)}")
    return mesh.replace(vertices=vertices, faces=faces, vertex_fields={}, face_fields={}, step="repair")
