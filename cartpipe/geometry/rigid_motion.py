"""Rigid motions given as 4x4 homogeneous matrices: how rigid a matrix is, its rotation angle, applying it.

Method: docs/methods/transform-align.md#transform
"""

from __future__ import annotations

import numpy as np

# Largest entry of |R^T R - I| and largest |det R - 1| accepted as rigid. A rotation
# printed with 6 decimals is off by up to ~3e-6; 1e-5 distorts a 100 mm joint by 1 um.
RIGID_TOLERANCE = 1e-5


def rigidity_error(linear: np.ndarray) -> float:
    """How far a 3x3 matrix is from a proper rotation: max of |R^T R - I| and |det R - 1|.

    Parameters
    ----------
    linear : (3, 3) float ndarray
        The linear part ``R`` of a homogeneous matrix.

    Returns
    -------
    float
        0 for a proper rotation; compare with :data:`RIGID_TOLERANCE`.

    Examples
    --------
    >>> rigidity_error(np.eye(3)), round(rigidity_error(2 * np.eye(3)), 9)
    (0.0, 7.0)
    """
    orthonormality = np.abs(linear.T @ linear - np.eye(3)).max()
    return float(max(orthonormality, abs(np.linalg.det(linear) - 1.0)))


def nearest_rotation(matrix: np.ndarray) -> np.ndarray:
    """The proper rotation nearest to a 3x3 matrix (Frobenius norm): ``U diag(1, 1, +-1) V^T`` of its SVD.

    For a matrix close to a rotation (one written with too few digits, or fitted to noisy markers)
    this is the rotation it stands for; for a covariance of point sets it is Kabsch's rotation
    (:func:`cartpipe.geometry.rigid_fit.rigid_fit`).

    Parameters
    ----------
    matrix : (3, 3) float ndarray

    Returns
    -------
    (3, 3) float ndarray
        Orthonormal, determinant +1.

    Examples
    --------
    A rotation by 30 degrees about z printed with 4 decimals:

    >>> rounded = np.array([[0.8660, -0.5, 0], [0.5, 0.8660, 0], [0, 0, 1]])
    >>> rotation = nearest_rotation(rounded)
    >>> round(rigidity_error(rounded), 6), rigidity_error(rotation) < 1e-12
    (4.4e-05, True)
    """
    u, _, vt = np.linalg.svd(matrix)
    correction = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    return u @ correction @ vt


def apply_transform(vertices: np.ndarray, faces: np.ndarray, matrix: np.ndarray):
    """Move vertices by a homogeneous matrix (column vectors: ``x' = R x + t``).

    A mirror (negative determinant) would turn every face inside out, so the winding
    is reversed with it: normals keep pointing to the same side of the surface.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    matrix : (4, 4) float ndarray

    Returns
    -------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Examples
    --------
    >>> m = np.eye(4); m[:3, 3] = [1, 2, 3]
    >>> apply_transform(np.zeros((1, 3)), np.zeros((0, 3), int), m)[0].tolist()
    [[1.0, 2.0, 3.0]]
    """
    linear, translation = matrix[:3, :3], matrix[:3, 3]
    moved = vertices @ linear.T + translation
    return moved, (faces[:, ::-1] if np.linalg.det(linear) < 0 else faces)


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation about its axis, in degrees: ``arccos((trace R - 1) / 2)``.

    Parameters
    ----------
    rotation : (3, 3) float ndarray
        A proper rotation (the trace is clipped to the valid range, for rounding).

    Returns
    -------
    float
        In [0, 180].

    Examples
    --------
    >>> quarter = np.array([[0., -1, 0], [1, 0, 0], [0, 0, 1]])
    >>> rotation_angle_deg(quarter), rotation_angle_deg(np.eye(3))
    (90.0, 0.0)
    """
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0))))
