"""``volume``: enclosed volume of a closed surface (Grabner et al. 2007, Section 3.7)."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, kernel
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.mean_thickness import mean_thickness_2v
from cartpipe.geometry.enclosed_volume import enclosed_volume

# Face fields of a stitched surface: ``part`` (0 cartilage, 1 bone, 2 strip), ``pair``.
PART_FIELD, PAIR_FIELD = "part", "pair"




@kernel(
    "volume",
    pops=[Input("mesh", keep=True, description="closed surface (left on the stack)")],
    pushes=[Output("volume", unit="mm^3", description="enclosed volume")],
)
def volume(ctx, mesh):
    """Volume enclosed by a closed, consistently oriented surface.

    Sums the signed tetrahedra from every triangle to the mesh centre (Grabner 3.7).
    An open or non-manifold mesh is refused: its "volume" would depend on where
    the centre is. A closed mesh whose normals point inwards gives a negative sum;
    its absolute value is reported with a warning.

    A surface stitched pair by pair (face fields ``pair`` and ``part`` from ``stitch``
    after ``pair_parts``) gets a per-part table in the step report (``parts``): each
    pair's volume, cartilage and bone areas as stitched and mean thickness
    ``2V / (A1 + A2)``; the volume pushed is their total.
    """
    report = mesh.edge_report
    if not report.is_closed_oriented_manifold:
        raise KernelError(
            f"mesh {mesh.label!r} is not a closed, consistently oriented surface: {report.problems()}",
            hint="stitch the cartilage and bone surfaces first (pipelines/volume.yaml), "
                 "or fill holes / repair the mesh",
        )
    signed = mesh.fact("enclosed_volume", lambda: enclosed_volume(mesh.vertices, mesh.faces))
    if signed < 0:
        ctx.warn(f"mesh {mesh.label!r} has inward-facing normals; reporting |volume|")
    if PAIR_FIELD in mesh.face_fields and PART_FIELD in mesh.face_fields:
        table = per_pair_table(mesh.vertices, mesh.faces, mesh.face_fields[PAIR_FIELD], mesh.face_fields[PART_FIELD])
        ctx.note(parts=table)
        for row in table:
            ctx.log(f"pair {row['pair']}: volume {row['volume_mm3']:.6g} mm^3, cartilage area "
                    f"{row['cartilage_area_mm2']:.6g} mm^2, mean thickness {row['mean_thickness_mm']:.4g} mm")
    return abs(signed)


def per_pair_table(vertices, faces, pair, part) -> list:
    """Volume, areas and mean thickness of every pair of a surface stitched pair by pair.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        One closed piece per pair.
    pair : (m,) int ndarray
        Pair of every face, 0-based.
    part : (m,) int ndarray
        0 cartilage, 1 bone, 2 strip.

    Returns
    -------
    list of dict
        One row per pair (numbered from 1): ``pair``, ``volume_mm3``, ``cartilage_area_mm2``,
        ``bone_area_mm2``, ``mean_thickness_mm``.
    """
    areas = triangle_areas(vertices, faces)
    rows = []
    for p in np.unique(pair):
        mine = pair == p
        volume_mm3 = abs(enclosed_volume(vertices, faces[mine]))
        a1, a2 = (float(areas[mine & (part == side)].sum()) for side in (0, 1))
        rows.append({"pair": int(p) + 1, "volume_mm3": volume_mm3, "cartilage_area_mm2": a1, "bone_area_mm2": a2,
                     "mean_thickness_mm": mean_thickness_2v(volume_mm3, a1, a2) if a1 + a2 > 0 else float("nan")})
    return rows
