"""``align_targets``: register two scans through photo targets (Ateshian et al. 1991, "Surface realignment").

The specimen carries alignment targets that do not move relative to the bone; their
coordinates measured in both scans give the rigid motion between the two frames
(least squares, Spoor & Veldpaus 1980; here through the SVD of the cross-covariance,
Kabsch 1976, with a guard against reflections).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import trimesh

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.kernels.io import SCALE_TO_MM

# Targets whose spread perpendicular to their main line is below this fraction of their
# size do not fix the rotation about that line.
COLLINEAR_RATIO = 1e-6


def rigid_fit(moving: np.ndarray, fixed: np.ndarray):
    """Least-squares rotation and translation that carry ``moving`` points onto ``fixed``.

    Minimises ``sum |R @ moving_i + t - fixed_i|^2`` over proper rotations
    (``det R = +1``): the SVD solution of the cross-covariance matrix, with the last
    singular direction reversed when the unconstrained optimum would be a reflection.

    Parameters
    ----------
    moving : (k, 3) float ndarray
        Target coordinates in the frame to be moved.
    fixed : (k, 3) float ndarray
        The same targets, same order, in the reference frame.

    Returns
    -------
    R : (3, 3) float ndarray
        Proper rotation matrix.
    t : (3,) float ndarray
        Translation; ``fixed ~ moving @ R.T + t``.
    rms : float
        Root-mean-square distance between the transformed moving targets and the fixed ones.

    Raises
    ------
    ValueError
        Fewer than three targets, mismatched shapes, or collinear targets (the
        rotation about their line would be undetermined).

    Examples
    --------
    >>> moving = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> R, t, rms = rigid_fit(moving, moving + [1, 2, 3])
    >>> np.allclose(R, np.eye(3)), t.round(12).tolist(), rms < 1e-12
    (True, [1.0, 2.0, 3.0], True)
    """
    moving = np.asarray(moving, dtype=np.float64)
    fixed = np.asarray(fixed, dtype=np.float64)
    if moving.ndim != 2 or moving.shape[1] != 3 or moving.shape != fixed.shape:
        raise ValueError(f"need two (k, 3) arrays of corresponding points, got {moving.shape} and {fixed.shape}")
    if len(moving) < 3:
        raise ValueError(f"{len(moving)} targets cannot fix a rigid transform: at least 3 non-collinear are needed")
    for name, points in (("moving", moving), ("fixed", fixed)):
        spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        if spread[1] <= COLLINEAR_RATIO * max(spread[0], np.finfo(float).tiny):
            raise ValueError(f"the {name} targets are collinear (or coincide): the rotation about their line "
                             "is undetermined; at least 3 non-collinear targets are needed")
    moving_centre, fixed_centre = moving.mean(axis=0), fixed.mean(axis=0)
    covariance = (fixed - fixed_centre).T @ (moving - moving_centre)
    u, _, vt = np.linalg.svd(covariance)
    correction = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rotation = u @ correction @ vt
    translation = fixed_centre - rotation @ moving_centre
    residual = moving @ rotation.T + translation - fixed
    rms = float(np.sqrt((residual ** 2).sum(axis=1).mean()))
    return rotation, translation, rms


def read_targets(path) -> tuple:
    """Read target coordinates from a CSV file.

    Rows are ``x, y, z`` or ``name, x, y, z``; a first row that is not numeric is a
    header and skipped. Blank lines and lines starting with ``#`` are ignored.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str or None
        Target names when the file has a name column, else None.
    points : (k, 3) float ndarray

    Raises
    ------
    KernelError
        Missing file, or a row that is not 3 numbers (optionally after a name).
    """
    path = Path(path)
    if not path.is_file():
        raise KernelError(f"target file {path} not found", hint="check moving_csv / fixed_csv")
    names, points = [], []
    with open(path, newline="") as handle:
        rows = [row for row in csv.reader(handle) if row and any(c.strip() for c in row)
                and not row[0].lstrip().startswith("#")]
    for number, row in enumerate(rows, start=1):
        cells = [c.strip() for c in row if c.strip() != ""]
        named = len(cells) == 4
        try:
            xyz = [float(c) for c in cells[-3:]] if len(cells) in (3, 4) else None
        except ValueError:
            xyz = None
        if xyz is None:
            if number == 1:
                continue
            raise KernelError(f"{path}: row {number} is {','.join(row)!r}, not 'x,y,z' or 'name,x,y,z'")
        names.append(cells[0] if named else None)
        points.append(xyz)
    if not points:
        raise KernelError(f"{path}: no target coordinates found", hint="one target per row: name,x,y,z or x,y,z")
    has_names = all(n is not None for n in names)
    return (names if has_names else None), np.array(points, dtype=np.float64).reshape(-1, 3)


def match_targets(moving_names, moving, fixed_names, fixed):
    """Pair the targets of two files: by name when both have names, else by row order.

    Returns
    -------
    moving, fixed : (k, 3) float ndarray
        Corresponding rows.
    names : list of str
        Names of the paired targets (row numbers when unnamed).
    unmatched : list of str
        Names found in only one of the files (left out of the fit).
    """
    if moving_names is None or fixed_names is None:
        if len(moving) != len(fixed):
            raise KernelError(f"the target files list {len(moving)} and {len(fixed)} targets",
                              hint="list the same targets in the same order, or add a name column to both")
        return moving, fixed, [str(i + 1) for i in range(len(moving))], []
    for names, which in ((moving_names, "moving"), (fixed_names, "fixed")):
        if len(set(names)) != len(names):
            raise KernelError(f"the {which} target file names a target twice")
    common = [name for name in moving_names if name in set(fixed_names)]
    unmatched = sorted(set(moving_names).symmetric_difference(fixed_names))
    moving_index = {n: i for i, n in enumerate(moving_names)}
    fixed_index = {n: i for i, n in enumerate(fixed_names)}
    return (moving[[moving_index[n] for n in common]], fixed[[fixed_index[n] for n in common]], common,
            unmatched)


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
    row order), this computes the least-squares rigid transform (SVD, proper
    rotation, never a reflection), applies it to the mesh on the stack and pushes
    the RMS residual of the targets, which is the registration error to report.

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
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    worst = int(np.argmax(residuals))
    ctx.note(targets=len(names), rotation_deg=round(float(angle), 6), translation_mm=translation.round(6).tolist(),
             rotation_matrix=rotation.round(9).tolist(), worst_target=names[worst],
             worst_residual_mm=round(float(residuals[worst]), 6))
    moved = trimesh.Trimesh(mesh.vertices @ rotation.T + translation, mesh.faces, process=False, validate=False)
    return mesh.replace(tm=moved, step=f"align_targets ({len(names)} targets, rms {rms:.4g} mm)"), rms
