"""Analytic surfaces, parameter domains, thickness fields and quadrature for synthetic specimens.

Every surface is a smooth map ``S(p, q)`` from a 2-D parameter plane to 3-D (mm). The
ellipsoids (spheres included) use the Lambert azimuthal equal-area coordinates of the unit
sphere, stretched by the semi-axes: the map is smooth over a whole hemisphere and beyond,
nearly area-preserving (so points spread uniformly in ``(p, q)`` are spread almost uniformly
on the surface) and has a closed-form inverse. Derivatives are analytic, so areas, swept
volumes and normals are integrated without finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

# Points of a closest-point projection move by less than this (in parameter units, ~1e-11 mm)
# once converged; Gauss-Newton contracts by ~distance x curvature per step, so 60 steps
# suffice for points up to several mm off a surface of ~20 mm radius.
_PROJECTION_TOLERANCE = 1e-13
_PROJECTION_MAX_STEPS = 60


@dataclass
class SurfaceSample:
    """A surface evaluated at parameter points (all arrays have one row per point).

    Attributes
    ----------
    points : (n, 3) ndarray
        Surface points ``S(p, q)`` in mm.
    d_p, d_q : (n, 3) ndarray
        Partial derivatives ``dS/dp`` and ``dS/dq``.
    normals : (n, 3) ndarray
        Unit normals, oriented out of the specimen's tissue.
    normals_p, normals_q : (n, 3) ndarray or None
        Partial derivatives of ``normals`` (only surfaces that others are offset from have them).
    """

    points: np.ndarray
    d_p: np.ndarray
    d_q: np.ndarray
    normals: np.ndarray
    normals_p: np.ndarray | None = None
    normals_q: np.ndarray | None = None

    @property
    def area_element(self) -> np.ndarray:
        """``|dS/dp x dS/dq|``: surface area per unit parameter area, shape ``(n,)``."""
        return np.linalg.norm(np.cross(self.d_p, self.d_q), axis=1)


def _normalized(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def rotation_about_y(angle_deg: float) -> np.ndarray:
    """Rotation matrix turning +z towards +x by ``angle_deg`` degrees."""
    a = np.radians(angle_deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


class EllipsoidSurface:
    """An ellipsoid in Lambert azimuthal equal-area coordinates around its local +z pole.

    ``(p, q)`` with ``rho = hypot(p, q)`` maps to the unit-sphere point
    ``(k p, k q, 1 - rho^2 / 2)`` with ``k = sqrt(1 - rho^2 / 4)`` (``rho = 2 sin(theta / 2)``
    for polar angle ``theta``; ``rho = sqrt(2)`` is the equator), which is then stretched by
    the semi-axes, rotated and translated.

    Parameters
    ----------
    semi_axes : sequence of 3 float
        Semi-axes ``(a, b, c)`` in mm along the local x, y, z axes.
    center : sequence of 3 float, optional
        Centre in mm.
    rotation : (3, 3) array_like, optional
        Local-to-world rotation; the cap's pole is ``rotation @ (0, 0, 1)``.
    normal_sign : {+1, -1}, optional
        +1: normals point out of the ellipsoid; -1: into it (a concave scan seen from inside).

    Examples
    --------
    >>> sphere = EllipsoidSurface((10.0, 10.0, 10.0))
    >>> sphere.evaluate(np.array([0.0]), np.array([0.0])).points
    array([[ 0.,  0., 10.]])
    """

    def __init__(self, semi_axes, center=(0.0, 0.0, 0.0), rotation=None, normal_sign=1.0):
        self.semi_axes = np.asarray(semi_axes, dtype=float)
        self.center = np.asarray(center, dtype=float)
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        self.normal_sign = float(normal_sign)

    def evaluate(self, p: np.ndarray, q: np.ndarray) -> SurfaceSample:
        """Points, first derivatives, unit normals and normal derivatives at ``(p, q)``.

        Parameters
        ----------
        p, q : (n,) ndarray
            Lambert coordinates, ``hypot(p, q) < 2``.

        Returns
        -------
        SurfaceSample
        """
        p = np.asarray(p, dtype=float)
        q = np.asarray(q, dtype=float)
        rho2 = p * p + q * q
        k = np.sqrt(1.0 - rho2 / 4.0)
        unit = np.stack([k * p, k * q, 1.0 - rho2 / 2.0], axis=-1)
        unit_p = np.stack([k - p * p / (4 * k), -p * q / (4 * k), -p], axis=-1)
        unit_q = np.stack([-p * q / (4 * k), k - q * q / (4 * k), -q], axis=-1)

        # The outward normal of an ellipsoid is the normalized gradient of
        # x^2/a^2 + y^2/b^2 + z^2/c^2, i.e. of unit / semi_axes in local coordinates.
        gradient = unit / self.semi_axes
        length = np.linalg.norm(gradient, axis=-1, keepdims=True)
        normal = gradient / length

        def normal_derivative(unit_d):
            gradient_d = unit_d / self.semi_axes
            along = np.sum(normal * gradient_d, axis=-1, keepdims=True)
            return (gradient_d - normal * along) / length

        to_world = self.rotation.T  # row vectors: v_world = v_local @ R^T
        sign = self.normal_sign
        return SurfaceSample(
            points=self.center + (unit * self.semi_axes) @ to_world,
            d_p=(unit_p * self.semi_axes) @ to_world,
            d_q=(unit_q * self.semi_axes) @ to_world,
            normals=sign * normal @ to_world,
            normals_p=sign * normal_derivative(unit_p) @ to_world,
            normals_q=sign * normal_derivative(unit_q) @ to_world,
        )

    def initial_parameters(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lambert coordinates of ``points`` scaled onto the ellipsoid along its centre rays.

        Exact for points on the ellipsoid; a starting guess for :func:`closest_parameters`
        otherwise.
        """
        local = (np.asarray(points, dtype=float) - self.center) @ self.rotation
        unit = _normalized(local / self.semi_axes)
        scale = np.sqrt(2.0 / (1.0 + unit[:, 2]))
        return unit[:, 0] * scale, unit[:, 1] * scale


class OffsetSurface:
    """A base surface moved along its unit normal by a thickness field: ``B + t n``.

    Parameters
    ----------
    base : EllipsoidSurface
        Surface that provides normal derivatives.
    thickness : DomeThickness or UniformThickness
        Offset distance in mm as a function of the base's parameters.
    """

    def __init__(self, base, thickness):
        self.base = base
        self.thickness = thickness

    def evaluate(self, p: np.ndarray, q: np.ndarray) -> SurfaceSample:
        """Points, first derivatives and unit normals of the offset surface at ``(p, q)``."""
        b = self.base.evaluate(p, q)
        t, t_p, t_q = self.thickness.evaluate(p, q)
        t, t_p, t_q = t[:, None], t_p[:, None], t_q[:, None]
        d_p = b.d_p + t * b.normals_p + t_p * b.normals
        d_q = b.d_q + t * b.normals_q + t_q * b.normals
        normals = _normalized(np.cross(d_p, d_q))
        # Keep the base's orientation (out of the tissue) whatever the parameter handedness.
        normals *= np.sign(np.sum(normals * b.normals, axis=1, keepdims=True))
        return SurfaceSample(points=b.points + t * b.normals, d_p=d_p, d_q=d_q, normals=normals)

    def initial_parameters(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Starting guess for :func:`closest_parameters`: the base surface's inverse map."""
        return self.base.initial_parameters(points)


def closest_parameters(surface, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, SurfaceSample]:
    """Parameters of the closest surface point to each of ``points`` (Gauss-Newton).

    Parameters
    ----------
    surface : EllipsoidSurface or OffsetSurface
    points : (n, 3) array_like
        Query points in mm, anywhere near the surface (within a few mm).

    Returns
    -------
    p, q : (n,) ndarray
        Parameters of the foot points.
    sample : SurfaceSample
        The surface evaluated at the foot points.
    """
    points = np.asarray(points, dtype=float)
    p, q = surface.initial_parameters(points)
    for _ in range(_PROJECTION_MAX_STEPS):
        s = surface.evaluate(p, q)
        residual = points - s.points
        # Normal equations of the 2x2 least-squares step [S_p S_q] delta = residual.
        g_pp = np.sum(s.d_p * s.d_p, axis=1)
        g_pq = np.sum(s.d_p * s.d_q, axis=1)
        g_qq = np.sum(s.d_q * s.d_q, axis=1)
        r_p = np.sum(s.d_p * residual, axis=1)
        r_q = np.sum(s.d_q * residual, axis=1)
        det = g_pp * g_qq - g_pq * g_pq
        step_p = (g_qq * r_p - g_pq * r_q) / det
        step_q = (g_pp * r_q - g_pq * r_p) / det
        p = p + step_p
        q = q + step_q
        if np.max(np.abs(step_p) + np.abs(step_q), initial=0.0) < _PROJECTION_TOLERANCE:
            break
    return p, q, surface.evaluate(p, q)


def signed_distance(surface, points: np.ndarray) -> np.ndarray:
    """Signed distance in mm from ``points`` to ``surface``, positive on the normals' side.

    The surface is taken as its analytic extension (not clipped to the specimen's rim).

    Examples
    --------
    >>> sphere = EllipsoidSurface((10.0, 10.0, 10.0))
    >>> signed_distance(sphere, np.array([[0.0, 0.0, 11.0], [3.0, 0.0, 0.0]]))
    array([ 1., -7.])
    """
    points = np.asarray(points, dtype=float)
    _, _, foot = closest_parameters(surface, points)
    return np.sum((points - foot.points) * foot.normals, axis=1)


class EllipseDomain:
    """A filled ellipse in the parameter plane (star-shaped about its centre).

    Parameters
    ----------
    center : sequence of 2 float
    radii : sequence of 2 float
        Semi-axes before rotation.
    angle_deg : float, optional
        Counter-clockwise rotation of the first semi-axis from the p axis.
    """

    def __init__(self, center, radii, angle_deg=0.0):
        self.center = np.asarray(center, dtype=float)
        self.radii = np.asarray(radii, dtype=float)
        self.angle = np.radians(angle_deg)

    def radius(self, phi: np.ndarray) -> np.ndarray:
        """Distance from the centre to the border in direction ``phi`` (radians)."""
        c = np.cos(phi - self.angle) / self.radii[0]
        s = np.sin(phi - self.angle) / self.radii[1]
        return 1.0 / np.sqrt(c * c + s * s)

    def to_unit_disk(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates ``(xi, eta)`` in which the domain is the unit disk (a linear map)."""
        dp, dq = p - self.center[0], q - self.center[1]
        cos_a, sin_a = np.cos(self.angle), np.sin(self.angle)
        return (cos_a * dp + sin_a * dq) / self.radii[0], (-sin_a * dp + cos_a * dq) / self.radii[1]

    def unit_disk_jacobian(self) -> np.ndarray:
        """``d(xi, eta) / d(p, q)`` as a 2x2 matrix."""
        cos_a, sin_a = np.cos(self.angle), np.sin(self.angle)
        return np.array([[cos_a, sin_a], [-sin_a, cos_a]]) / self.radii[:, None]


class GrownDomain:
    """A star-shaped domain whose border lies a fixed surface distance outside another's.

    Each border point moves outward along its ray from the centre until the arc on
    ``surface`` is ``margin_mm`` long, to first order (the margin is a few mm on a
    surface whose radii of curvature are tens of mm).

    Parameters
    ----------
    base : EllipseDomain
    surface : EllipsoidSurface
    margin_mm : float
    """

    def __init__(self, base, surface, margin_mm):
        self.base = base
        self.center = base.center
        self.surface = surface
        self.margin_mm = float(margin_mm)

    def radius(self, phi: np.ndarray) -> np.ndarray:
        """Distance from the centre to the border in direction ``phi`` (radians)."""
        phi = np.asarray(phi, dtype=float)
        r = self.base.radius(phi)
        s = self.surface.evaluate(self.center[0] + r * np.cos(phi), self.center[1] + r * np.sin(phi))
        radial_speed = np.linalg.norm(s.d_p * np.cos(phi)[:, None] + s.d_q * np.sin(phi)[:, None], axis=1)
        return r + self.margin_mm / radial_speed


def polar_coordinates(domain, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rho, phi)`` of parameter points about the domain's centre."""
    dp, dq = np.asarray(p) - domain.center[0], np.asarray(q) - domain.center[1]
    return np.hypot(dp, dq), np.arctan2(dq, dp)


def polar_quadrature(domain, resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature nodes and weights over a star-shaped parameter domain.

    Polar coordinates about the domain centre, ``rho = sigma R(phi)``: Gauss-Legendre with
    ``resolution`` nodes in ``sigma`` and the trapezoidal rule with ``4 resolution`` nodes in
    the periodic ``phi``. Both converge exponentially for smooth integrands (the polar
    Jacobian ``rho`` removes the centre's coordinate singularity), so doubling
    ``resolution`` measures the error.

    Parameters
    ----------
    domain : EllipseDomain or GrownDomain
    resolution : int

    Returns
    -------
    p, q, weights : (4 resolution^2,) ndarray
        ``sum(weights * f(p, q))`` approximates the integral of ``f dp dq``.

    Examples
    --------
    >>> p, q, w = polar_quadrature(EllipseDomain((0, 0), (2.0, 1.0)), 16)
    >>> bool(np.isclose(w.sum(), 2 * np.pi))
    True
    """
    sigma, sigma_weights = np.polynomial.legendre.leggauss(resolution)
    sigma, sigma_weights = (sigma + 1.0) / 2.0, sigma_weights / 2.0
    n_phi = 4 * resolution
    phi = 2.0 * np.pi * np.arange(n_phi) / n_phi
    radius = domain.radius(phi)
    rho = sigma[None, :] * radius[:, None]
    p = domain.center[0] + rho * np.cos(phi)[:, None]
    q = domain.center[1] + rho * np.sin(phi)[:, None]
    weights = (2.0 * np.pi / n_phi) * (sigma * sigma_weights)[None, :] * (radius * radius)[:, None]
    return p.ravel(), q.ravel(), weights.ravel()


def domain_parameter_area(domain) -> float:
    """Area of a star-shaped domain in the parameter plane (``1/2 integral of R(phi)^2``)."""
    phi = np.linspace(0.0, 2.0 * np.pi, 2048, endpoint=False)
    return float(np.pi * np.mean(domain.radius(phi) ** 2))


class DomeThickness:
    """Cartilage-like thickness over an elliptic region: thick inside, thin at the rim.

    In the region's unit-disk coordinates ``(xi, eta)`` with ``s^2 = xi^2 + eta^2``::

        t = t_rim + (t_center - t_rim) (1 - s^2) (1 + a1 xi + a2 eta + a3 xi eta)

    equal to ``t_rim`` on the whole rim, ``t_center`` at the region's centre, and off-centre,
    not rotationally symmetric maximum in between (the factor in brackets must stay positive
    on the disk, which :meth:`validate` checks).

    Parameters
    ----------
    region : EllipseDomain
    center_mm, rim_mm : float
    asymmetry : sequence of 3 float
        ``(a1, a2, a3)``.
    """

    def __init__(self, region, center_mm, rim_mm, asymmetry):
        self.region = region
        self.center_mm = float(center_mm)
        self.rim_mm = float(rim_mm)
        self.a1, self.a2, self.a3 = (float(a) for a in asymmetry)

    def validate(self) -> str | None:
        """Return a message if the parameters do not give a positive dome, else None."""
        if not 0.0 < self.rim_mm < self.center_mm:
            return "the layer thickness needs 0 < rim thickness < centre thickness"
        # The bracket is harmonic in (xi, eta), so its minimum over the disk lies on the rim.
        phi = np.linspace(0.0, 2.0 * np.pi, 721)
        xi, eta = np.cos(phi), np.sin(phi)
        if np.min(1.0 + self.a1 * xi + self.a2 * eta + self.a3 * xi * eta) <= 0.05:
            return "the thickness asymmetry coefficients are too large (the dome would not stay positive)"
        return None

    def evaluate(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Thickness and its parameter derivatives ``(t, dt/dp, dt/dq)`` in mm."""
        xi, eta = self.region.to_unit_disk(np.asarray(p, dtype=float), np.asarray(q, dtype=float))
        height = self.center_mm - self.rim_mm
        bowl = 1.0 - xi * xi - eta * eta
        tilt = 1.0 + self.a1 * xi + self.a2 * eta + self.a3 * xi * eta
        t = self.rim_mm + height * bowl * tilt
        t_xi = height * (-2.0 * xi * tilt + bowl * (self.a1 + self.a3 * eta))
        t_eta = height * (-2.0 * eta * tilt + bowl * (self.a2 + self.a3 * xi))
        jac = self.region.unit_disk_jacobian()
        return t, t_xi * jac[0, 0] + t_eta * jac[1, 0], t_xi * jac[0, 1] + t_eta * jac[1, 1]

    def extremes(self, resolution: int) -> tuple[float, float]:
        """Minimum and maximum thickness over the closed region.

        The minimum is ``t_rim`` (the bracket is positive, so the interior is thicker than the
        rim); the maximum comes from the best quadrature node, polished by L-BFGS-B with the
        analytic gradient (so it is exact to ~1e-12 mm, independently of ``resolution``).
        """
        p, q, _ = polar_quadrature(self.region, resolution)
        start = int(np.argmax(self.evaluate(p, q)[0]))

        def negative_thickness(x):
            t, t_p, t_q = self.evaluate(x[:1], x[1:])
            return -t[0], -np.array([t_p[0], t_q[0]])

        best = scipy.optimize.minimize(
            negative_thickness,
            [p[start], q[start]],
            jac=True,
            method="L-BFGS-B",
            options={"gtol": 1e-14, "ftol": 1e-16},
        )
        return self.rim_mm, float(-best.fun)


class UniformThickness:
    """A constant thickness (the concentric sphere shell).

    Parameters
    ----------
    value_mm : float
    """

    def __init__(self, value_mm):
        self.value_mm = float(value_mm)

    def validate(self) -> str | None:
        """Return a message if the thickness is not positive, else None."""
        return None if self.value_mm > 0 else "the shell thickness must be positive"

    def evaluate(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Thickness and its (zero) parameter derivatives in mm."""
        shape = np.shape(p)
        return np.full(shape, self.value_mm), np.zeros(shape), np.zeros(shape)

    def extremes(self, resolution: int) -> tuple[float, float]:
        """Minimum and maximum thickness (both the constant)."""
        return self.value_mm, self.value_mm
