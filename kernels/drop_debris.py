"""``drop_debris``: keep every substantial part of a scan, drop loose fragments by size.

Method: docs/methods/components.md (cartpipe.geometry.components).
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, Output, Param, kernel
from cartpipe.geometry.components import substantial_pieces
from cartpipe.kernels._support import MIN_PART_FRACTION, PIECE_FIELD, refuse_unmerged_export

# The largest piece of a scan holds most of its area (a tibial plateau: half); under a quarter,
# the pieces may be one surface whose faces do not share their corners.
UNMERGED_SUSPICION_SHARE = 0.25


@kernel(
    "drop_debris",
    pops=[Input("mesh")],
    pushes=[Output("mesh", like="mesh", description="the substantial parts; face field `piece` (0: largest)")],
    params=[
        Param("min_part_fraction", float, MIN_PART_FRACTION, min=0.0, max=1.0,
              description="edge-connected pieces with less than this share of the largest piece's area are "
                          "debris (1: keep the largest piece only)"),
    ],
)
def drop_debris(ctx, mesh, *, min_part_fraction):
    """Keep the parts of a scan (e.g. both tibial plateaus) and drop loose fragments by size.

    Every edge-connected piece holding at least ``min_part_fraction`` of the largest piece's
    area stays, numbered in the face field ``piece``; refuses an unmerged export (run
    ``repair`` first). Method: docs/methods/components.md#drop_debris.
    """
    labels = mesh.face_labels
    kept_parts, rank, area = substantial_pieces(labels, mesh.face_areas, min_part_fraction)
    keep = rank[labels] >= 0
    dropped_faces = int(mesh.n_faces - keep.sum())
    # A scan is its largest pieces plus specks; many pieces of similar size are an unmerged export.
    if dropped_faces > mesh.n_faces / 2 or area.max() < UNMERGED_SUSPICION_SHARE * area.sum():
        refuse_unmerged_export(mesh, f"{len(area)} pieces",
                               f"its largest piece holds {100 * area.max() / area.sum():.2g} % of the area",
                               "drop_debris")
    counts = np.bincount(labels)
    ctx.note(parts_kept=[{"faces": int(counts[p]), "area_mm2": float(area[p])} for p in kept_parts],
             pieces_dropped=int(len(area) - len(kept_parts)), faces_dropped=dropped_faces,
             area_dropped_mm2=float(area.sum() - area[kept_parts].sum()))
    if len(kept_parts) > 1:
        ctx.log(f"{mesh.label}: kept {len(kept_parts)} parts of " + ", ".join(
            f"{area[p]:.4g}" for p in kept_parts) + " mm^2")
    # Each kept face's piece, largest first: lets pair_parts skip labelling a one-piece surface.
    labelled = mesh.with_fields(face={PIECE_FIELD: rank[labels]})
    if dropped_faces:
        ctx.log(f"{mesh.label}: dropped {len(area) - len(kept_parts)} pieces of debris ({dropped_faces} faces)")
        return labelled.submesh(keep, step="drop_debris")
    return labelled.replace(step="drop_debris")
