"""``align_targets``: register two scans through photo targets (Ateshian et al. 1991, "Surface realignment").

The specimen carries alignment targets that do not move relative to the bone; their
coordinates measured in both scans give the rigid motion between the two frames
(:func:`cartpipe.geometry.rigid_fit.rigid_fit`). Method: docs/methods/transform-align.md.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.rigid_fit import rigid_fit
from cartpipe.geometry.rigid_motion import rotation_angle_deg
from cartpipe.geometry.units import SCALE_TO_MM
from cartpipe.kernels._support import match_targets, read_targets


@kernel(
    "align_targets",
    pops=[Input("mesh", description="the scan to move (e.g. the bone scan)")],
    pushes=[
        Output("mesh", like="mesh", description="the scan in the frame of the fixed targets"),
        Output("target_rms_residual", unit="mm", description="RMS distance of the targets after the fit"),
    ],
    params=[
        Param("moving_csv", "path", description="targets measured in the frame of this mesh (name,x,y,z or x,y,z)"),
        Param("fixed_csv", "path", description="the same targets measured in the reference frame"),
        Param("units", str, "mm", description="units of the target coordinates", choices=tuple(SCALE_TO_MM)),
    ],
)
def align_targets(ctx, mesh, *, moving_csv, fixed_csv, units):
    """Move a scan into another scan's frame through alignment targets seen in both.

    Ateshian et al. (1991) photograph the cartilage, dissolve it, photograph the
    bone, and bring both into one frame through targets fixed to the specimen. Given
    the target coordinates in both frames (two CSV files, one target per row,
    ``name,x,y,z`` or ``x,y,z``; paired by name when both files have names, else by
    row order), this finds the least-squares rigid transform (a proper rotation,
    never a reflection), applies it to the mesh on the stack and pushes the RMS
    residual of the targets, which is the registration error to report.

    At least three non-collinear targets are required (twelve in the paper). The
    target coordinates must be in ``units`` (converted to mm); the mesh is in mm.
    """
    scale = SCALE_TO_MM[units]
    moving_names, moving = read_targets(moving_csv)
    fixed_names, fixed = read_targets(fixed_csv)
    moving, fixed, names, unmatched = match_targets(moving_names, moving * scale, fixed_names, fixed * scale)
    if unmatched:
        ctx.warn(f"targets named in only one of the files are left out of the fit: {', '.join(unmatched)}")
    try:
        rotation, translation, rms = rigid_fit(moving, fixed)
    except ValueError as exc:
        raise KernelError(f"cannot align with these targets: {exc}",
                          hint="measure at least 3 targets that are not on one line, in both scans") from None
    residuals = np.linalg.norm(moving @ rotation.T + translation - fixed, axis=1)
    worst = int(np.argmax(residuals))
    ctx.note(targets=len(names), rotation_deg=round(rotation_angle_deg(rotation), 6), translation_mm=translation.round(6).tolist(),
             rotation_matrix=rotation.round(9).tolist(), worst_target=names[worst],
             worst_residual_mm=round(float(residuals[worst]), 6))
    return (mesh.replace(vertices=mesh.vertices @ rotation.T + translation,
                         step=f"align_targets ({len(names)} targets, rms {rms:.4g} mm)"), rms)
