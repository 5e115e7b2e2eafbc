"""``align_targets``: register two scans through photo targets (Ateshian et al. 1991, "Surface realignment").

Method: docs/methods/transform-align.md#align_targets.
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

    Reads the targets measured in both frames (two CSV files), moves the mesh on the stack by
    their least-squares rigid motion and pushes the RMS residual of the targets, the
    registration error to report. Method: docs/methods/transform-align.md#align_targets.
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
