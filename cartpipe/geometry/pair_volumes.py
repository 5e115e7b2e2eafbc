"""Volume, areas and mean thickness of every closed piece of a surface stitched pair by pair.

Method: docs/methods/volume-area.md
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.mean_thickness import mean_thickness_2v


def pair_volumes(vertices, faces, pair, part, face_areas) -> list:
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
    face_areas : (m,) float ndarray
        Area of every face.

    Returns
    -------
    list of dict
        One row per pair (numbered from 1): ``pair``, ``volume_mm3``, ``cartilage_area_mm2``,
        ``bone_area_mm2``, ``mean_thickness_mm`` (``2 V / (A1 + A2)``).

    Examples
    --------
    Two unit cubes, each a closed pair (top: cartilage, bottom: bone, sides: strip):

    >>> import trimesh
    >>> cube = trimesh.creation.box()
    >>> v = np.vstack([cube.vertices, cube.vertices + 5])
    >>> f = np.vstack([cube.faces, cube.faces + 8])
    >>> normal_z = np.tile(cube.face_normals[:, 2], 2)
    >>> part = np.where(normal_z > 0.5, 0, np.where(normal_z < -0.5, 1, 2))
    >>> rows = pair_volumes(v, f, np.repeat([0, 1], 12), part, np.full(24, 0.5))
    >>> [(row["pair"], round(row["volume_mm3"], 9), row["mean_thickness_mm"]) for row in rows]
    [(1, 1.0, 1.0), (2, 1.0, 1.0)]
    """
    rows = []
    for p in np.unique(pair):
        mine = pair == p
        volume_mm3 = abs(enclosed_volume(vertices, faces[mine]))
        a1, a2 = (float(face_areas[mine & (part == side)].sum()) for side in (0, 1))
        rows.append({"pair": int(p) + 1, "volume_mm3": volume_mm3, "cartilage_area_mm2": a1, "bone_area_mm2": a2,
                     "mean_thickness_mm": mean_thickness_2v(volume_mm3, a1, a2) if a1 + a2 > 0 else float("nan")})
    return rows
