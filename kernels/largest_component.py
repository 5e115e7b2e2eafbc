"""``largest_component``: keep the mesh of interest (Grabner et al. 2007, Section 3.1).

Method: docs/methods/components.md (cartpipe.geometry.components).
"""

from __future__ import annotations

from cartpipe import Input, Output, kernel
from cartpipe.geometry.components import largest_component_mask
from cartpipe.kernels._support import refuse_unmerged_export


@kernel("largest_component", pops=[Input("mesh")], pushes=[Output("mesh", like="mesh")])
def largest_component(ctx, mesh):
    """Keep only the largest edge-connected component (by face count); drop loose fragments.

    Refuses an unmerged export (run ``repair`` first). Method: docs/methods/components.md.
    """
    mask, n_components = largest_component_mask(mesh.faces, mesh.n_vertices, mesh.face_labels)
    dropped_faces = int(mesh.n_faces - mask.sum())
    if dropped_faces > mesh.n_faces / 2:
        refuse_unmerged_export(mesh, f"{n_components} components",
                               f"keeping the largest would keep {int(mask.sum())} of {mesh.n_faces} faces",
                               "largest_component")
    ctx.note(components=n_components, components_dropped=n_components - 1, faces_dropped=dropped_faces)
    if dropped_faces:
        ctx.log(f"{mesh.label}: dropped {n_components - 1} components ({dropped_faces} faces)")
        return mesh.submesh(mask, step="largest_component")
    return mesh
