"""``largest_component``: keep the mesh of interest (Grabner et al. 2007, Section 3.1).

Method: docs/methods/components.md (cartpipe.geometry.components).
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, Output, kernel
from cartpipe.geometry.components import largest_component_mask
from cartpipe.kernels._support import MIN_PART_FRACTION, refuse_unmerged_export


@kernel("largest_component", pops=[Input("mesh")], pushes=[Output("mesh", like="mesh")])
def largest_component(ctx, mesh):
    """Keep only the largest edge-connected component (by face count); drop loose fragments.

    Warns when a dropped part is as large as ``drop_debris`` keeps (at least 5 % of the largest),
    e.g. a tibia's second plateau; refuses an unmerged export (run ``repair`` first).
    Method: docs/methods/components.md.
    """
    mask, n_components = largest_component_mask(mesh.faces, mesh.n_vertices, mesh.face_labels)
    dropped_faces = int(mesh.n_faces - mask.sum())
    if dropped_faces > mesh.n_faces / 2:
        refuse_unmerged_export(mesh, f"{n_components} components",
                               f"keeping the largest would keep {int(mask.sum())} of {mesh.n_faces} faces",
                               "largest_component")
    ctx.note(components=n_components, components_dropped=n_components - 1, faces_dropped=dropped_faces)
    if dropped_faces:
        # Parts as large as drop_debris keeps (a tibia's second plateau) are not debris: say so.
        labels = mesh.face_labels
        area = np.bincount(labels, weights=mesh.face_areas)
        kept = np.unique(labels[mask])
        substantial = np.flatnonzero(area >= MIN_PART_FRACTION * area[kept].max())
        substantial = substantial[~np.isin(substantial, kept)]
        if len(substantial):
            share = 100 * area[substantial].sum() / area.sum()
            ctx.warn(f"{mesh.label}: dropped {len(substantial)} other substantial part(s) of "
                     + ", ".join(f"{a:.4g}" for a in sorted(area[substantial], reverse=True))
                     + f" mm^2 ({share:.0f} % of the surface): only the largest is measured; "
                     "drop_debris keeps every part")
        ctx.log(f"{mesh.label}: dropped {n_components - 1} components ({dropped_faces} faces)")
        return mesh.submesh(mask, step="largest_component")
    return mesh
