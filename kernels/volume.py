"""``volume``: enclosed volume of a closed surface (Grabner et al. 2007, Section 3.7).

Method: docs/methods/volume-area.md.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, kernel
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.pair_volumes import pair_volumes

# Face fields of a stitched surface: ``part`` (0 cartilage, 1 bone, 2 strip), ``pair``.
PART_FIELD, PAIR_FIELD = "part", "pair"
# |V| / extent^3 below this is no solid: a plate 0.1 mm thin and 30 mm across has 1e-4, a sphere 0.52.
FLAT_VOLUME_RATIO = 1e-8


@kernel(
    "volume",
    pops=[Input("mesh", keep=True, description="closed surface (left on the stack)")],
    pushes=[Output("volume", unit="mm^3", description="enclosed volume")],
)
def volume(ctx, mesh):
    """Volume enclosed by a closed, consistently oriented surface.

    An open or non-manifold mesh is refused; a surface stitched pair by pair gets a per-pair
    table in the step report (``parts``). Method: docs/methods/volume-area.md#volume.
    """
    report = mesh.edge_report
    if not report.is_closed_oriented_manifold:
        raise KernelError(
            f"mesh {mesh.label!r} is not a closed, consistently oriented surface: {report.problems()}",
            hint="stitch the cartilage and bone surfaces first (pipelines/volume.yaml), "
                 "or fill holes / repair the mesh",
        )
    signed = mesh.fact("enclosed_volume", lambda: enclosed_volume(mesh.vertices, mesh.faces))
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if not abs(signed) > FLAT_VOLUME_RATIO * extent ** 3:
        # A closed surface flattened onto a plane (or folded onto itself) encloses nothing: no cartilage.
        raise KernelError(f"mesh {mesh.label!r} encloses no volume ({abs(signed):.3g} mm^3 inside a surface "
                          f"{extent:.4g} mm across): it is flat or folded onto itself",
                          hint="check the file: a segmentation's cartilage solid encloses its volume")
    if signed < 0:
        ctx.warn(f"mesh {mesh.label!r} has inward-facing normals; reporting |volume|")
    if PAIR_FIELD in mesh.face_fields and PART_FIELD in mesh.face_fields:
        table = pair_volumes(mesh.vertices, mesh.faces, mesh.face_fields[PAIR_FIELD], mesh.face_fields[PART_FIELD],
                             mesh.face_areas)
        ctx.note(parts=table)
        for row in table:
            ctx.log(f"pair {row['pair']}: volume {row['volume_mm3']:.6g} mm^3, cartilage area "
                    f"{row['cartilage_area_mm2']:.6g} mm^2, mean thickness {row['mean_thickness_mm']:.4g} mm")
    return abs(signed)
