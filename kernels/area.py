"""``area``: total surface area of a mesh (Grabner et al. 2007, Section 3.7).

Method: docs/methods/volume-area.md.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel

#: No human joint surface or bone has more area than this (mm^2, 0.2 m^2; the libhip m4 femur, the
#: largest surface in ../shared/real-data, has 27501 mm^2): a mm file read as cm measures 100 times its
#: area (the libhip m3 cartilage: 1,013,998.7 mm^2 with exit 0).
MAX_AREA_MM2 = 200_000.0


@kernel(
    "area",
    pops=[Input("mesh", keep=True, description="surface to measure (left on the stack)")],
    pushes=[Output("area", unit="mm^2", description="sum of the triangle areas")],
    params=[Param("max_area_mm2", float, MAX_AREA_MM2, unit="mm^2", min=0, exclusive_min=True,
                  description="larger areas stop the run: no human joint surface or bone is that large "
                              "(the units are wrong); raise it for other specimens")],
)
def area(ctx, mesh, *, max_area_mm2=MAX_AREA_MM2):
    """Total surface area: the sum of the areas of all triangles.

    Works on open and closed meshes. Use ``as:`` to name the result
    (``- area: {as: cartilage_area}``). A surface with edges shared by more than two faces
    (duplicated faces, fins) or without area is refused: its sum is not a surface's area.
    """
    fins = mesh.edge_report.nonmanifold_edges
    if fins:
        # A file whose faces are all listed twice measured twice its area, with exit 0.
        faces = mesh.faces
        repeated = int(np.count_nonzero((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                                        | (faces[:, 2] == faces[:, 0])))
        cause = (f"{repeated} faces name a vertex twice (zero-area faces, whose edges count twice), or faces are "
                 "duplicated or fins" if repeated else "duplicated faces or fins")
        raise KernelError(f"{mesh.label}: {fins} edges are shared by more than two faces ({cause}), so the sum of "
                          "its triangles is not the area of a surface",
                          hint="add a `repair` step after `load` (pip install 'cartpipe[repair]'), or re-export "
                               "the surface")
    if not mesh.area > 0:
        raise KernelError(f"{mesh.label}: its triangles have no area (all of them degenerate)",
                          hint="the file is corrupt: re-export it from the scanner or segmentation software")
    if mesh.area > max_area_mm2:
        raise KernelError(f"{mesh.label}: an area of {mesh.area:.6g} mm^2 is more than any human joint surface or "
                          f"bone has (max_area_mm2 = {max_area_mm2:g})",
                          hint="check the units the file was read in (--set units=mm, cm or m as it is: a mm file "
                               "read as cm measures 100 times its area), or raise max_area_mm2 on the area step")
    return mesh.area
