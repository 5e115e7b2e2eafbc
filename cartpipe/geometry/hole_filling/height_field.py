"""A polynomial height field over a best-fit plane, fitted to the surface around a hole.

References: see :mod:`cartpipe.geometry.hole_filling`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HeightField:
    """A polynomial height field over a plane: ``origin + u e1 + v e2 + z(u, v) normal``.

    Attributes
    ----------
    origin : (3,) ndarray
    frame : (3, 3) ndarray
        Rows e1, e2, normal (right-handed, normal on the surface's front side).
    coefficients : (c,) ndarray
        Of the monomials ``(u/scale)^i (v/scale)^j``, ``i + j <= degree``.
    degree : int
    scale : float
        Radius of the fitted points in the plane, for a well-conditioned fit.
    residual : float
        RMS height residual of the fitted points.
    """

    origin: np.ndarray
    frame: np.ndarray
    coefficients: np.ndarray
    degree: int
    scale: float
    residual: float

    def to_plane(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) points -> (n, 3) plane coordinates (u, v, height)."""
        return (points - self.origin) @ self.frame.T

    def height(self, uv: np.ndarray) -> np.ndarray:
        return _monomials(uv / self.scale, self.degree) @ self.coefficients

    def max_slope(self, uv: np.ndarray) -> float:
        """Largest gradient magnitude of the height field at the given plane points."""
        step = 1e-4 * self.scale
        du = (self.height(uv + [step, 0]) - self.height(uv - [step, 0])) / (2 * step)
        dv = (self.height(uv + [0, step]) - self.height(uv - [0, step])) / (2 * step)
        return float(np.sqrt(du**2 + dv**2).max())

    def lift(self, uv: np.ndarray) -> np.ndarray:
        """Plane points -> (n, 3) points on the fitted surface."""
        return self.origin + uv @ self.frame[:2] + np.outer(self.height(uv), self.frame[2])


def _monomials(uv: np.ndarray, degree: int) -> np.ndarray:
    powers = [(i, total - i) for total in range(degree + 1) for i in range(total + 1)]
    return np.stack([uv[:, 0] ** i * uv[:, 1] ** j for i, j in powers], axis=1)


def fit_height_field(points: np.ndarray, front: np.ndarray, max_degree: int) -> HeightField:
    """Least-squares polynomial height field over the best-fit plane of ``points``.

    The degree (1 to ``max_degree``) is the one the Bayesian information criterion prefers.
    Method: docs/methods/hole-filling.md#the-patch

    Parameters
    ----------
    points : (n, 3) float ndarray
        The surface vertices around a hole.
    front : (3,) float ndarray
        A direction on the surface's front side (e.g. its vector area); the plane
        normal is flipped to agree with it.
    max_degree : int
        Highest polynomial degree tried; degrees with fewer than two points per
        coefficient are skipped.

    Returns
    -------
    HeightField

    Examples
    --------
    >>> uv = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    >>> field = fit_height_field(np.c_[uv, 0.1 * uv[:, 0] ** 2], np.array([0, 0, 1.0]), 3)
    >>> bool(field.residual < 1e-8)  # a parabola is fitted exactly, up to rounding
    True
    """
    from scipy.linalg import solve_triangular

    origin = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - origin, full_matrices=False)
    normal = axes[2] if np.dot(axes[2], front) >= 0 else -axes[2]
    e1 = axes[0]
    frame = np.stack([e1, np.cross(normal, e1), normal])
    local = (points - origin) @ frame.T
    scale = float(np.linalg.norm(local[:, :2], axis=1).max()) or 1.0
    n = len(points)
    # Residuals below 1e-7 of the patch size (~nm) are rounding: exact fits tie, and
    # the lowest degree wins.
    exact_fit = (1e-7 * scale) ** 2
    degrees = [d for d in range(1, max_degree + 1) if d == 1 or n >= (d + 1) * (d + 2)]
    basis = _monomials(local[:, :2] / scale, degrees[-1])
    # Normal equations on monomials scaled to the unit disk are well conditioned, and
    # small LAPACK calls avoid OpenBLAS's threaded QR, which stalls on a busy machine.
    # Monomials come ordered by total degree, so the Cholesky factor of the full Gram
    # matrix holds that of every lower degree in its leading block.
    factor = np.linalg.cholesky(basis.T @ basis)
    moments = basis.T @ local[:, 2]
    best = None
    for degree in degrees:
        size = (degree + 1) * (degree + 2) // 2
        lower = factor[:size, :size]
        coefficients = solve_triangular(lower.T, solve_triangular(lower, moments[:size], lower=True), lower=False)
        rss = float(np.sum((local[:, 2] - basis[:, :size] @ coefficients) ** 2))
        score = n * math.log(max(rss / n, exact_fit)) + size * math.log(n)
        if best is None or score < best[0]:
            best = (score, degree, coefficients, math.sqrt(rss / n))
    _, degree, coefficients, residual = best
    return HeightField(origin, frame, coefficients, degree, scale, residual)
