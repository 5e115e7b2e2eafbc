"""Least-squares rigid transform between two matched point sets (Kabsch/Horn).

Method: docs/methods/transform-align.md#align_targets

References
----------
Kabsch W (1976). A solution for the best rotation to relate two sets of vectors. Acta
Crystallogr A 32:922-923.

Spoor CW, Veldpaus FE (1980). Rigid body motion calculated from spatial co-ordinates of
markers. J Biomech 13(4):391-393.

Ateshian GA, Soslowsky LJ, Mow VC (1991). Quantitation of articular surface topography and
cartilage thickness in knee joints using stereophotogrammetry. J Biomech 24(8):761-776.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.rigid_motion import nearest_rotation

# Targets whose spread perpendicular to their main line is below this fraction of their
# size do not fix the rotation about that line.
COLLINEAR_RATIO = 1e-6
# Nearly collinear targets fix the rotation about their line only to the fit's residual over
# their spread across it: a fit whose misplacement at the targets' own extent is predicted
# larger than this many times its residual is refused (six targets on an 80 mm line with
# 0.05 mm noise: 0.06 mm residual, 27 mm misplacement).
ILL_CONDITIONED_FACTOR = 10.0
# Point sets whose spreads differ by more than this factor are not one set moved rigidly (units).
SIZE_RATIO = 1.5
# A residual above this share of the targets' spread means the points do not correspond.
MISMATCH_SHARE = 0.2


def rigid_fit(moving: np.ndarray, fixed: np.ndarray):
    """Least-squares rotation and translation that carry ``moving`` points onto ``fixed``.

    Minimises ``sum |R @ moving_i + t - fixed_i|^2`` over proper rotations (``det R = +1``).
    Method: docs/methods/transform-align.md#align_targets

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
        Fewer than three targets, mismatched shapes, collinear targets or nearly collinear ones
        with noise (the rotation about their line would be undetermined), two sets of different
        sizes (units), or a residual of a fifth of their spread (the points do not correspond).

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
    # A rigid motion keeps the points' spread: two sets of very different sizes are in other units.
    size = [float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean())) for points in (moving, fixed)]
    if max(size) > SIZE_RATIO * max(min(size), np.finfo(float).tiny):
        raise ValueError(f"the moving targets spread {size[0]:.4g} and the fixed ones {size[1]:.4g} (RMS about their "
                         f"centres), {max(size) / max(min(size), np.finfo(float).tiny):.3g} times apart: no rigid motion "
                         "changes a size; check that both are in the same units (mm, m)")
    covariance = (fixed - fixed_centre).T @ (moving - moving_centre)
    rotation = nearest_rotation(covariance)
    translation = fixed_centre - rotation @ moving_centre
    residual = moving @ rotation.T + translation - fixed
    rms = float(np.sqrt((residual ** 2).sum(axis=1).mean()))
    if rms > MISMATCH_SHARE * size[1]:
        raise ValueError(f"the fit leaves a residual of {rms:.4g}, {100 * rms / size[1]:.0f} % of the targets' spread: "
                         "the points do not correspond (check their names or order in both files)")
    # The rotation about the targets' main line rests on their spread across it: its error is about
    # the residual over that spread (root-sum-square of the two smaller singular values), and it moves
    # the farthest targets (sqrt(3) RMS lengths along the line from their centre) by that angle times it.
    spread = np.linalg.svd(moving - moving_centre, compute_uv=False)
    across = float(np.hypot(spread[1], spread[2]))
    reach = np.sqrt(3.0 / len(moving)) * float(spread[0])
    misplacement = rms * reach / max(across, np.finfo(float).tiny)
    if misplacement > ILL_CONDITIONED_FACTOR * rms and misplacement > 1e-9 * reach:
        raise ValueError(f"the targets lie nearly on a line ({2 * reach:.3g} long, {across / np.sqrt(len(moving)):.2g} "
                         f"RMS across it): the rotation about it is fixed only to about {misplacement / reach:.2g} rad, "
                         f"which can move the farthest targets by ~{misplacement:.2g} in the targets' units although "
                         f"the residual is {rms:.2g}; spread the targets in two directions")
    return rotation, translation, rms
