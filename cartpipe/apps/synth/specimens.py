"""Specimen kinds, their parameters, analytic ground truth, and the truth API for tests.

Three kinds:

``layer``
    Bone: a cap of a tri-axial ellipsoid (normals are not radial). Cartilage: the bone
    offset along its outward normal by a dome-shaped thickness field over an elliptic region.
``sphere-shell``
    The same construction on a sphere with constant thickness: every truth value has a
    closed form, which proves the layer quadrature.
``contact``
    Surface A: a convex spherical cap. Surface B: a concave spherical cap of larger radius,
    pressed into A by a known depth, optionally offset and tilted.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cartpipe.errors import UserError
from cartpipe.apps.synth.geometry import (
    DomeThickness,
    EllipseDomain,
    EllipsoidSurface,
    GrownDomain,
    OffsetSurface,
    UniformThickness,
    closest_parameters,
    polar_coordinates,
    polar_quadrature,
    rotation_about_y,
    signed_distance,
)
from cartpipe.apps.synth.meshing import ScanSurface

KINDS = ("layer", "contact", "sphere-shell")

#: Contact rule of Grabner et al. 2007, Section 3.8: in contact where -eps2 < gap < eps1.
DEFAULT_EPS1_MM = 0.01
DEFAULT_EPS2_MM = 1.0
#: The (eps1, eps2) pairs tabulated in a contact specimen's truth.json.
CONTACT_TABLE = tuple((e1, e2) for e2 in (1.0, 0.1) for e1 in (0.01, 0.1, 0.2, 0.5))

#: Default quadrature resolutions (Gauss nodes in sigma for a layer, rays for a contact).
LAYER_RESOLUTION = 64
CONTACT_RESOLUTION = 8192

# Scanned domains stay inside this Lambert radius (the equator is at sqrt(2)), so every
# scan is a cap that a scanner looking down its axis could see.
_MAX_LAMBERT_RADIUS = 1.35
# Accept points this far outside the rim (relative, in the parameter plane) as on it:
# PLY files hold float32 coordinates, ~1e-6 mm off the analytic surface.
_RIM_TOLERANCE = 1e-5

UNITS = {
    "cartilage_volume": "mm^3",
    "cartilage_area": "mm^2",
    "bone_area": "mm^2",
    "bone_scan_area": "mm^2",
    "mean_thickness_2v": "mm",
    "mean_normal_thickness_area_weighted": "mm",
    "thickness_min": "mm",
    "thickness_max": "mm",
    "thickness_sd": "mm",
    "thickness_cov": "%",
    "surface_a_area": "mm^2",
    "surface_b_area": "mm^2",
    "contact_area": "mm^2",
    "contact_fraction": "%",
    "contact_area_without_border_rule": "mm^2",
    "max_overlap_depth": "mm",
    "eps1": "mm",
    "eps2": "mm",
}


@dataclass(frozen=True)
class ScanOptions:
    """How the two surfaces of a specimen are scanned (shared by all kinds).

    Attributes
    ----------
    faces : int
        Approximate triangle count of each surface (fragments come on top).
    seed : int
        Seed of all randomness (point sets, holes, fragments, noise).
    noise_mm : float
        Standard deviation of Gaussian vertex noise along the true normal.
    holes : int
        Holes per surface, away from the rim.
    fragments : int
        Loose debris pieces per surface.
    overhang_mm : float
        How far the bone scan extends past the cartilage rim (layer kinds).
    tissue_mm : float
        Extra lift of the cartilage surface at its rim by other tissue (layer kinds).
    tissue_band_mm : float
        Width of the rim band the tissue lift fades over (quadratically, to zero). The
        default 0.3 mm is a thin flap at the border, as in Grabner's Fig. 6b; a wider band
        tapers below d0 and the paper's trimming cannot remove that part (see docs).
    hole_radius_range_mm, fragment_radius_range_mm, fragment_distance_range_mm : (float, float)
        Uniform ranges of the hole semi-axis, fragment radius and fragment distance off the surface.
    """

    faces: int = 20000
    seed: int = 0
    noise_mm: float = 0.0
    holes: int = 0
    fragments: int = 0
    overhang_mm: float = 0.0
    tissue_mm: float = 0.0
    tissue_band_mm: float = 0.3
    hole_radius_range_mm: tuple = (0.5, 1.5)
    fragment_radius_range_mm: tuple = (0.6, 2.0)
    fragment_distance_range_mm: tuple = (0.5, 3.0)


@dataclass(frozen=True)
class LayerGeometry:
    """Geometry of a ``layer`` specimen.

    Attributes
    ----------
    semi_axes_mm : (float, float, float)
        Bone ellipsoid semi-axes; the cap is around the +z pole.
    region_center, region_radii : (float, float)
        Cartilage region: an ellipse in the Lambert plane (unit-sphere coordinates:
        radius ``2 sin(theta / 2)`` at polar angle ``theta``).
    region_angle_deg : float
        Rotation of the region ellipse.
    thickness_center_mm, thickness_rim_mm : float
        Thickness at the region's centre and along its whole rim.
    thickness_asymmetry : (float, float, float)
        ``(a1, a2, a3)`` of :class:`~cartpipe.apps.synth.geometry.DomeThickness`.
    """

    semi_axes_mm: tuple = (24.0, 20.0, 17.0)
    region_center: tuple = (0.08, -0.05)
    region_radii: tuple = (0.9, 0.7)
    region_angle_deg: float = 20.0
    thickness_center_mm: float = 3.0
    thickness_rim_mm: float = 0.05
    thickness_asymmetry: tuple = (0.3, -0.15, 0.2)


@dataclass(frozen=True)
class ShellGeometry:
    """Geometry of a ``sphere-shell`` specimen: bone sphere cap, cartilage concentric above.

    Attributes
    ----------
    radius_mm : float
        Bone sphere radius.
    thickness_mm : float
        Constant cartilage thickness.
    cap_half_angle_deg : float
        Polar half-angle of both caps.
    """

    radius_mm: float = 20.0
    thickness_mm: float = 2.0
    cap_half_angle_deg: float = 50.0


@dataclass(frozen=True)
class ContactGeometry:
    """Geometry of a ``contact`` specimen.

    Surface A is the cap of half-angle ``cap_a_half_angle_deg`` around +z of a sphere of
    radius ``radius_a_mm`` centred at the origin. Surface B lies on a sphere of radius
    ``radius_b_mm`` whose centre is ``offset_mm`` along +x and below A's centre so that A
    pokes ``overlap_mm`` out of it; B's cap axis is tilted by ``tilt_deg`` from +z towards +x.

    Attributes
    ----------
    radius_a_mm, radius_b_mm : float
    cap_a_half_angle_deg, cap_b_half_angle_deg : float
    overlap_mm : float
        Maximum interpenetration depth (along A's normal).
    offset_mm : float
        Lateral offset of B's sphere centre (moves the contact zone on A).
    tilt_deg : float
        Tilt of B's cap about B's centre (moves B's border towards the contact zone).
    """

    radius_a_mm: float = 20.0
    radius_b_mm: float = 23.0
    cap_a_half_angle_deg: float = 40.0
    cap_b_half_angle_deg: float = 36.0
    overlap_mm: float = 0.3
    offset_mm: float = 0.5
    tilt_deg: float = 8.0


GEOMETRY_OF_KIND = {"layer": LayerGeometry, "sphere-shell": ShellGeometry, "contact": ContactGeometry}


def _from_plain(cls, values: dict):
    """Build a frozen dataclass from JSON-like values (lists back to tuples)."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(names)
    if unknown:
        raise UserError(f"unknown {cls.__name__} parameter(s): {', '.join(sorted(unknown))}")
    converted = {k: tuple(v) if isinstance(names[k].default, tuple) else v for k, v in values.items()}
    return cls(**converted)


@dataclass(frozen=True)
class SpecimenParams:
    """Everything that determines a specimen: kind, geometry and scan options.

    Examples
    --------
    >>> params = SpecimenParams.create("contact", faces=5000, overlap_mm=0.5)
    >>> params.geometry.overlap_mm, params.scan.faces
    (0.5, 5000)
    >>> SpecimenParams.from_dict(params.to_dict()) == params
    True
    """

    kind: str
    geometry: object
    scan: ScanOptions = field(default_factory=ScanOptions)

    @classmethod
    def create(cls, kind: str, **options) -> SpecimenParams:
        """Defaults of ``kind`` with ``options`` (names of geometry or scan fields) overridden."""
        if kind not in GEOMETRY_OF_KIND:
            raise UserError(f"unknown specimen kind {kind!r}", hint=f"use one of {', '.join(KINDS)}")
        geometry_cls = GEOMETRY_OF_KIND[kind]
        geometry_names = {f.name for f in dataclasses.fields(geometry_cls)}
        geometry = {k: v for k, v in options.items() if k in geometry_names}
        scan = {k: v for k, v in options.items() if k not in geometry_names}
        return cls(kind, _from_plain(geometry_cls, geometry), _from_plain(ScanOptions, scan))

    def to_dict(self) -> dict:
        """JSON-ready dict: ``{"kind", "geometry": {...}, "scan": {...}}``."""
        return {"kind": self.kind, "geometry": dataclasses.asdict(self.geometry), "scan": dataclasses.asdict(self.scan)}

    @classmethod
    def from_dict(cls, values: dict) -> SpecimenParams:
        """Inverse of :meth:`to_dict` (e.g. the ``params`` of a ``truth.json``)."""
        kind = values["kind"]
        if kind not in GEOMETRY_OF_KIND:
            raise UserError(f"unknown specimen kind {kind!r}", hint=f"use one of {', '.join(KINDS)}")
        return cls(
            kind, _from_plain(GEOMETRY_OF_KIND[kind], values["geometry"]), _from_plain(ScanOptions, values["scan"])
        )


def _lambert_radius(half_angle_deg: float) -> float:
    """Lambert-plane radius of a spherical cap of the given polar half-angle."""
    return 2.0 * np.sin(np.radians(half_angle_deg) / 2.0)


def _max_radius_from_origin(domain) -> float:
    phi = np.linspace(0.0, 2.0 * np.pi, 1024, endpoint=False)
    r = domain.radius(phi)
    return float(np.max(np.hypot(domain.center[0] + r * np.cos(phi), domain.center[1] + r * np.sin(phi))))


def _relative_change(new: dict, old: dict) -> float:
    """Largest relative difference between two dicts of values (absolute where the value is 0)."""
    return max(abs(new[k] - old[k]) / (abs(new[k]) if new[k] != 0 else 1.0) for k in new)


def _with_units(values: dict) -> dict:
    return {name: {"value": float(value), "unit": UNITS[name]} for name, value in values.items()}


class LayerModel:
    """A ``layer`` or ``sphere-shell`` specimen: bone cap plus cartilage offset along its normal.

    Parameters
    ----------
    params : SpecimenParams
        Of kind ``layer`` or ``sphere-shell``.
    """

    surface_names = ("cartilage", "bone")

    def __init__(self, params: SpecimenParams):
        self.params = params
        g, scan = params.geometry, params.scan
        if params.kind == "layer":
            self.bone = EllipsoidSurface(g.semi_axes_mm)
            self.region = EllipseDomain(g.region_center, g.region_radii, g.region_angle_deg)
            self.thickness = DomeThickness(
                self.region, g.thickness_center_mm, g.thickness_rim_mm, g.thickness_asymmetry
            )
        else:
            self.bone = EllipsoidSurface((g.radius_mm,) * 3)
            cap = _lambert_radius(g.cap_half_angle_deg)
            self.region = EllipseDomain((0.0, 0.0), (cap, cap))
            self.thickness = UniformThickness(g.thickness_mm)
        self.cartilage = OffsetSurface(self.bone, self.thickness)
        self.bone_domain = (
            GrownDomain(self.region, self.bone, scan.overhang_mm) if scan.overhang_mm > 0 else self.region
        )

    def validate(self) -> None:
        """Raise :class:`UserError` if the parameters do not describe a valid layer."""
        g = self.params.geometry
        axes = g.semi_axes_mm if self.params.kind == "layer" else (g.radius_mm,)
        if min(axes) <= 0:
            raise UserError("the bone radii (semi-axes) must be positive")
        problem = self.thickness.validate()
        if problem:
            raise UserError(problem)
        if _max_radius_from_origin(self.bone_domain) > _MAX_LAMBERT_RADIUS:
            raise UserError(
                "the scanned bone region reaches past the ellipsoid's equator",
                hint="use a smaller region, cap angle or --overhang",
            )

    def scan_surfaces(self) -> list[ScanSurface]:
        """The cartilage scan (with the tissue artifact, if asked for) and the bone scan."""
        lift = self._tissue_lift if self.params.scan.tissue_mm > 0 else None
        return [
            ScanSurface("cartilage", self.cartilage, self.region, lift=lift),
            ScanSurface("bone", self.bone, self.bone_domain),
        ]

    def _tissue_lift(self, p, q, sample):
        """Displacement of cartilage points near the rim by other tissue, ``(n, 3)`` mm.

        Along the bone normal (the thickness direction), by ``tissue (1 - d / band)^2`` at
        distance ``d`` from the rim: the rim appears ``tissue`` mm thicker, fading to nothing
        ``band`` mm inside.
        """
        scan = self.params.scan
        rho, phi = polar_coordinates(self.region, p, q)
        radial = sample.d_p * np.cos(phi)[:, None] + sample.d_q * np.sin(phi)[:, None]
        rim_distance_mm = (self.region.radius(phi) - rho) * np.linalg.norm(radial, axis=1)
        amount = scan.tissue_mm * np.clip(1.0 - rim_distance_mm / scan.tissue_band_mm, 0.0, 1.0) ** 2
        return amount[:, None] * self.bone.evaluate(p, q).normals

    def quadrature_truth(self, resolution: int) -> dict:
        """Truth values by polar Gauss/trapezoid quadrature over the cartilage region.

        The swept volume uses the volume element of the normal segments,
        ``det(B_p + s n_p, B_q + s n_q, n) = c0 + c1 s + c2 s^2``, integrated exactly in ``s``
        from 0 to ``t``.

        Parameters
        ----------
        resolution : int
            Gauss nodes along each ray (rays: four times as many).

        Returns
        -------
        dict
            ``{name: float}`` for the layer truth fields (see ``UNITS``).
        """
        p, q, w = polar_quadrature(self.region, resolution)
        bone = self.bone.evaluate(p, q)
        cartilage = self.cartilage.evaluate(p, q)
        t = self.thickness.evaluate(p, q)[0]
        n = bone.normals
        c0 = np.sum(np.cross(bone.d_p, bone.d_q) * n, axis=1)
        c1 = np.sum((np.cross(bone.d_p, bone.normals_q) + np.cross(bone.normals_p, bone.d_q)) * n, axis=1)
        c2 = np.sum(np.cross(bone.normals_p, bone.normals_q) * n, axis=1)
        volume = abs(np.sum(w * (c0 * t + c1 * t**2 / 2.0 + c2 * t**3 / 3.0)))
        bone_weights = w * bone.area_element
        bone_area = np.sum(bone_weights)
        cartilage_area = np.sum(w * cartilage.area_element)
        mean = np.sum(bone_weights * t) / bone_area
        sd = np.sqrt(np.sum(bone_weights * (t - mean) ** 2) / bone_area)
        t_min, t_max = self.thickness.extremes(resolution)
        pb, qb, wb = polar_quadrature(self.bone_domain, resolution)
        return {
            "cartilage_volume": volume,
            "cartilage_area": cartilage_area,
            "bone_area": bone_area,
            "bone_scan_area": np.sum(wb * self.bone.evaluate(pb, qb).area_element),
            "mean_thickness_2v": 2.0 * volume / (cartilage_area + bone_area),
            "mean_normal_thickness_area_weighted": mean,
            "thickness_min": t_min,
            "thickness_max": t_max,
            "thickness_sd": sd,
            "thickness_cov": 100.0 * sd / mean,
        }

    def closed_form_truth(self) -> dict:
        """Exact truth of a ``sphere-shell`` (concentric caps of radii R and R + T).

        Examples
        --------
        >>> model = LayerModel(SpecimenParams.create("sphere-shell", radius_mm=10.0, thickness_mm=1.0))
        >>> round(model.closed_form_truth()["mean_normal_thickness_area_weighted"], 12)
        1.0
        """
        if self.params.kind != "sphere-shell":
            raise ValueError("only a sphere-shell has a closed form")
        g = self.params.geometry
        r, t = g.radius_mm, g.thickness_mm
        cap = 1.0 - np.cos(np.radians(g.cap_half_angle_deg))
        bone_area = 2.0 * np.pi * r * r * cap
        cartilage_area = 2.0 * np.pi * (r + t) ** 2 * cap
        volume = 2.0 * np.pi / 3.0 * ((r + t) ** 3 - r**3) * cap
        # The overhang domain grows the Lambert radius by margin / |dB/drho| = margin cos(theta/2) / R.
        half = np.radians(g.cap_half_angle_deg) / 2.0
        grown = _lambert_radius(g.cap_half_angle_deg) + self.params.scan.overhang_mm * np.cos(half) / r
        return {
            "cartilage_volume": volume,
            "cartilage_area": cartilage_area,
            "bone_area": bone_area,
            "bone_scan_area": 2.0 * np.pi * r * r * (1.0 - np.cos(2.0 * np.arcsin(grown / 2.0))),
            "mean_thickness_2v": 2.0 * volume / (cartilage_area + bone_area),
            "mean_normal_thickness_area_weighted": t,
            "thickness_min": t,
            "thickness_max": t,
            "thickness_sd": 0.0,
            "thickness_cov": 0.0,
        }

    def truth_sections(self, resolution: int | None = None) -> tuple[dict, dict]:
        """The ``truth`` and ``quadrature`` sections of ``truth.json``."""
        resolution = resolution or LAYER_RESOLUTION
        values = self.quadrature_truth(resolution)
        if self.params.kind == "sphere-shell":
            exact = self.closed_form_truth()
            quadrature = {
                "method": "closed form; the layer quadrature at this resolution differs by the error given",
                "resolution": resolution,
                "estimated_relative_error": _relative_change(values, exact),
            }
            return _with_units(exact), quadrature
        quadrature = {
            "method": "polar Gauss-Legendre x periodic trapezoid over the cartilage region; "
            "error = largest relative change from half the resolution",
            "resolution": resolution,
            "estimated_relative_error": _relative_change(values, self.quadrature_truth(resolution // 2)),
        }
        return _with_units(values), quadrature

    def thickness_at(self, points: np.ndarray) -> np.ndarray:
        """True thickness (mm) at points on (or near) the bone surface.

        Each point is projected onto the analytic bone surface; outside the cartilage
        region the result is NaN.
        """
        p, q, _ = closest_parameters(self.bone, points)
        rho, phi = polar_coordinates(self.region, p, q)
        t = self.thickness.evaluate(p, q)[0]
        return np.where(rho <= self.region.radius(phi) * (1.0 + _RIM_TOLERANCE), t, np.nan)

    def surface(self, which: str):
        """The analytic surface called ``which`` (``"cartilage"`` or ``"bone"``)."""
        return {"cartilage": self.cartilage, "bone": self.bone}[which]


class ContactModel:
    """A ``contact`` specimen: convex cap A pressed into concave cap B of larger radius.

    Parameters
    ----------
    params : SpecimenParams
        Of kind ``contact``.
    """

    surface_names = ("surface_a", "surface_b")

    def __init__(self, params: SpecimenParams):
        self.params = params
        g = params.geometry
        self.radius_a, self.radius_b = float(g.radius_a_mm), float(g.radius_b_mm)
        self.center_distance = self.radius_b - self.radius_a + g.overlap_mm
        height = np.sqrt(max(self.center_distance**2 - g.offset_mm**2, 0.0))
        self.center_b = np.array([g.offset_mm, 0.0, -height])
        # A's deepest point (furthest from B's centre) lies on this ray from A's centre.
        self.axis = -self.center_b / self.center_distance
        self.axis_b = rotation_about_y(g.tilt_deg) @ np.array([0.0, 0.0, 1.0])
        self.cos_cap_a = np.cos(np.radians(g.cap_a_half_angle_deg))
        self.cos_cap_b = np.cos(np.radians(g.cap_b_half_angle_deg))
        self.surface_a = EllipsoidSurface((self.radius_a,) * 3)
        self.surface_b = EllipsoidSurface(
            (self.radius_b,) * 3, center=self.center_b, rotation=rotation_about_y(g.tilt_deg), normal_sign=-1.0
        )
        cap_a, cap_b = _lambert_radius(g.cap_a_half_angle_deg), _lambert_radius(g.cap_b_half_angle_deg)
        self.domain_a = EllipseDomain((0.0, 0.0), (cap_a, cap_a))
        self.domain_b = EllipseDomain((0.0, 0.0), (cap_b, cap_b))
        self._exit_angles = {}

    def validate(self) -> None:
        """Raise :class:`UserError` if the parameters do not describe a valid contact."""
        g, scan = self.params.geometry, self.params.scan
        if scan.overhang_mm > 0 or scan.tissue_mm > 0:
            raise UserError("--overhang and --tissue apply to layer specimens only")
        if not 0 < g.radius_a_mm < g.radius_b_mm:
            raise UserError("a contact needs 0 < radius of A < radius of B (a convex cap in a wider concave one)")
        if g.overlap_mm < 0:
            raise UserError("the overlap depth must not be negative")
        if g.offset_mm < 0 or g.offset_mm >= self.center_distance:
            raise UserError(
                f"the offset must lie in [0, {self.center_distance:.3g}) mm for these radii and overlap",
                hint="B's centre is offset sideways at a fixed distance from A's centre",
            )
        for angle in (g.cap_a_half_angle_deg, g.cap_b_half_angle_deg):
            if not 0 < angle <= 80:
                raise UserError("cap half-angles must lie in (0, 80] degrees")
        if not (self.axis[2] > self.cos_cap_a and self.axis @ self.axis_b > self.cos_cap_b):
            raise UserError(
                "the deepest overlap point lies outside surface A or beyond B's border",
                hint="use a smaller --offset-mm or --tilt-deg",
            )

    def scan_surfaces(self) -> list[ScanSurface]:
        """The two contact scans, A and B."""
        return [
            ScanSurface("surface_a", self.surface_a, self.domain_a),
            ScanSurface("surface_b", self.surface_b, self.domain_b),
        ]

    def _gap_and_hit(self, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed gap along A's normal at A's points ``R_A directions``, and where the normal line meets B's sphere.

        Positive gap: B lies ahead along A's outward normal; negative: A has passed through B.
        """
        on_a = self.radius_a * directions
        towards = on_a - self.center_b
        along = np.sum(towards * directions, axis=-1)
        # Root of |on_a + g n - c_B| = R_B nearest to A (B's sphere is larger and A's
        # centre lies inside it, so the discriminant is positive).
        gap = -along + np.sqrt(along * along + self.radius_b**2 - np.sum(towards * towards, axis=-1))
        return gap, on_a + gap[..., None] * directions

    def _inside_margin(self, directions: np.ndarray, with_border_rule: bool) -> np.ndarray:
        """Positive where A's point is inside A's cap (and, with the rule, opposite B's cap)."""
        margin = directions[..., 2] - self.cos_cap_a
        if with_border_rule:
            _, hit = self._gap_and_hit(directions)
            margin = np.minimum(margin, (hit - self.center_b) @ self.axis_b / self.radius_b - self.cos_cap_b)
        return margin

    def _ray_frame(self) -> tuple[np.ndarray, np.ndarray]:
        first = np.cross(self.axis, [0.0, 1.0, 0.0])
        first /= np.linalg.norm(first)
        return first, np.cross(self.axis, first)

    def exit_angles(self, rays: int, with_border_rule: bool) -> np.ndarray:
        """Angle from the contact axis at which each ray on A leaves the admissible region.

        Rays are great circles on A starting at the deepest point (inside both caps, see
        :meth:`validate`); the first exit is bracketed on a 1-degree grid and refined by
        bisection to machine precision.

        Parameters
        ----------
        rays : int
            Number of equally spaced ray directions ``beta``.
        with_border_rule : bool
            Also stop where A's normal line passes B's border (Grabner 3.8, step 3).

        Returns
        -------
        (rays,) ndarray
            Exit angles in radians.
        """
        key = (rays, with_border_rule)
        if key in self._exit_angles:
            return self._exit_angles[key]
        first, second = self._ray_frame()
        beta = 2.0 * np.pi * np.arange(rays) / rays
        heading = np.cos(beta)[:, None] * first + np.sin(beta)[:, None] * second

        def margin_at(alpha):
            directions = np.cos(alpha)[..., None] * self.axis + np.sin(alpha)[..., None] * heading[:, None, :]
            return self._inside_margin(directions, with_border_rule)

        grid = np.radians(np.arange(0.0, 91.0, 1.0))
        inside = margin_at(np.broadcast_to(grid, (rays, len(grid)))) > 0
        first_out = np.argmin(inside, axis=1)
        if np.any(inside[:, 0] == 0) or np.any(inside.all(axis=1)):
            raise RuntimeError("contact region does not start inside and end inside a hemisphere")
        reentry = np.cumsum(~inside, axis=1) > 0
        if np.any(reentry & inside):
            raise RuntimeError("contact region is not star-shaped about the deepest point")
        low, high = grid[first_out - 1], grid[first_out]
        for _ in range(60):
            middle = 0.5 * (low + high)
            is_inside = margin_at(middle[:, None])[:, 0] > 0
            low, high = np.where(is_inside, middle, low), np.where(is_inside, high, middle)
        self._exit_angles[key] = 0.5 * (low + high)
        return self._exit_angles[key]

    def gap_band_angle(self, gap_mm: float) -> float:
        """Angle from the contact axis at which the gap along A's normal equals ``gap_mm``.

        The gap depends on that angle alone (the two sphere centres lie on the axis):
        ``g(a) = sqrt(R_B^2 - D^2 sin^2 a) - D cos a - R_A``, increasing from ``-overlap``.
        """
        d, r_a, r_b = self.center_distance, self.radius_a, self.radius_b
        cosine = (r_b**2 - d**2 - (gap_mm + r_a) ** 2) / (2.0 * d * (gap_mm + r_a))
        return float(np.arccos(np.clip(cosine, -1.0, 1.0)))

    def contact_areas(self, eps1_mm: float, eps2_mm: float, resolution: int) -> dict:
        """Contact area on A by the rule ``-eps2 < gap < eps1``, with and without the border rule.

        For each ray the admitted angles form ``[a(-eps2), min(a(eps1), exit(beta))]``; its
        area is integrated exactly in the angle and by the periodic trapezoidal rule in
        ``beta`` (second order where the limiting constraint switches).

        Returns
        -------
        dict
            ``contact_area``, ``contact_fraction`` (% of A) and ``contact_area_without_border_rule``.
        """
        inner, outer = self.gap_band_angle(-eps2_mm), self.gap_band_angle(eps1_mm)
        areas = {}
        for name, rule in (("contact_area", True), ("contact_area_without_border_rule", False)):
            end = np.minimum(outer, self.exit_angles(resolution, rule))
            band = np.where(end > inner, np.cos(inner) - np.cos(end), 0.0)
            areas[name] = self.radius_a**2 * 2.0 * np.pi * np.mean(band)
        areas["contact_fraction"] = 100.0 * areas["contact_area"] / self.area_a()
        return areas

    def area_a(self) -> float:
        """Area of surface A (a spherical cap)."""
        return 2.0 * np.pi * self.radius_a**2 * (1.0 - self.cos_cap_a)

    def _table(self, resolution: int) -> list[dict]:
        return [
            {"eps1": eps1, "eps2": eps2, **self.contact_areas(eps1, eps2, resolution)} for eps1, eps2 in CONTACT_TABLE
        ]

    def truth_sections(self, resolution: int | None = None) -> tuple[dict, dict]:
        """The ``truth`` and ``quadrature`` sections of ``truth.json``."""
        resolution = resolution or CONTACT_RESOLUTION
        table, coarse = self._table(resolution), self._table(resolution // 2)
        headline = self.contact_areas(DEFAULT_EPS1_MM, DEFAULT_EPS2_MM, resolution)
        truth = _with_units(
            {
                "surface_a_area": self.area_a(),
                "surface_b_area": 2.0 * np.pi * self.radius_b**2 * (1.0 - self.cos_cap_b),
                "eps1": DEFAULT_EPS1_MM,
                "eps2": DEFAULT_EPS2_MM,
                **headline,
                "max_overlap_depth": self.params.geometry.overlap_mm,
            }
        )
        truth["contact_table"] = [_with_units(row) for row in table]
        quadrature = {
            "method": "rays from the deepest point on A: exact in the angle, periodic trapezoid over rays; "
            "error = largest relative change from half the rays",
            "resolution": resolution,
            "estimated_relative_error": max(_relative_change(new, old) for new, old in zip(table, coarse)),
        }
        return truth, quadrature

    def gap_at(self, points: np.ndarray) -> np.ndarray:
        """Signed gap (mm) along A's normal at points on (or near) surface A.

        Points are projected radially onto A's sphere. NaN where A's normal line passes
        outside B's border.
        """
        points = np.asarray(points, dtype=float)
        directions = points / np.linalg.norm(points, axis=1, keepdims=True)
        gap, hit = self._gap_and_hit(directions)
        opposite = (hit - self.center_b) @ self.axis_b / self.radius_b >= self.cos_cap_b
        return np.where(opposite, gap, np.nan)

    def surface(self, which: str):
        """The analytic surface called ``which`` (``"surface_a"`` or ``"surface_b"``)."""
        return {"surface_a": self.surface_a, "surface_b": self.surface_b}[which]


def build_model(params: SpecimenParams):
    """The analytic model of a specimen (:class:`LayerModel` or :class:`ContactModel`)."""
    return ContactModel(params) if params.kind == "contact" else LayerModel(params)


def _coerce_params(params) -> SpecimenParams:
    if isinstance(params, SpecimenParams):
        return params
    if isinstance(params, ContactGeometry):
        return SpecimenParams("contact", params)
    return SpecimenParams.from_dict(params)


def contact_truth(params, eps1_mm: float, eps2_mm: float, resolution: int = CONTACT_RESOLUTION) -> dict:
    """Contact-area truth of a contact specimen for any ``eps1``, ``eps2``.

    Parameters
    ----------
    params : SpecimenParams, ContactGeometry or dict
        The specimen (a dict as in ``truth.json``'s ``params``).
    eps1_mm : float
        Largest gap still in contact.
    eps2_mm : float
        Largest overlap still in contact.
    resolution : int, optional
        Number of rays of the quadrature.

    Returns
    -------
    dict
        ``contact_area`` (mm^2), ``contact_fraction`` (% of A's area),
        ``contact_area_without_border_rule`` (mm^2), ``surface_a_area`` (mm^2) and
        ``max_overlap_depth`` (mm), as plain floats.

    Examples
    --------
    >>> tight = contact_truth(ContactGeometry(), 0.01, 1.0)
    >>> loose = contact_truth(ContactGeometry(), 0.2, 1.0)
    >>> bool(0 < tight["contact_area"] < loose["contact_area"])
    True
    """
    params = _coerce_params(params)
    if params.kind != "contact":
        raise UserError(f"contact truth needs a contact specimen, not {params.kind!r}")
    model = ContactModel(params)
    model.validate()
    areas = model.contact_areas(eps1_mm, eps2_mm, resolution)
    return {
        **{k: float(v) for k, v in areas.items()},
        "surface_a_area": model.area_a(),
        "max_overlap_depth": float(params.geometry.overlap_mm),
    }


class SpecimenTruth:
    """Ground truth of a generated specimen, with the analytic model to query it.

    Obtain it with :func:`load_truth`. ``truth["cartilage_volume"]`` is the value of a truth
    field (a float in its documented unit).

    Attributes
    ----------
    kind : str
    params : SpecimenParams
    values : dict of str to float
        The scalar truth fields.
    document : dict
        The parsed ``truth.json``.
    directory : Path or None
    """

    def __init__(self, document: dict, directory: Path | None = None):
        self.document = document
        self.directory = directory
        self.kind = document["kind"]
        self.params = SpecimenParams.from_dict(document["params"])
        self.model = build_model(self.params)
        self.values = {k: v["value"] for k, v in document["truth"].items() if isinstance(v, dict) and "value" in v}

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def path(self, which: str) -> Path:
        """Path of the mesh file of surface ``which`` (e.g. ``"bone"``)."""
        return Path(self.directory) / self.document["meshes"][which]["file"]

    def thickness_at(self, points_on_bone) -> np.ndarray:
        """Exact cartilage thickness at points on the bone surface.

        Parameters
        ----------
        points_on_bone : (n, 3) array_like
            Points on or near the bone surface, e.g. the bone mesh's vertices; each is
            projected onto the analytic bone surface first.

        Returns
        -------
        (n,) ndarray
            Thickness along the bone normal in mm (Ateshian et al. 1991); NaN outside the
            cartilage region (e.g. on the overhang).

        Examples
        --------
        >>> import tempfile, trimesh
        >>> from cartpipe.apps.synth import generate_specimen
        >>> truth = load_truth(generate_specimen(SpecimenParams.create("layer", faces=2000, seed=1),
        ...                                      tempfile.mkdtemp()))
        >>> bone = trimesh.load(truth.path("bone"), process=False)
        >>> thickness = truth.thickness_at(bone.vertices)  # compare a thickness map with this
        >>> round(float(np.nanmax(thickness)), 3)
        3.073
        """
        if self.kind == "contact":
            raise UserError("a contact specimen has no cartilage thickness", hint="use gap_at()")
        return self.model.thickness_at(np.asarray(points_on_bone, dtype=float))

    def distance_to_true_surface(self, points, which: str) -> np.ndarray:
        """Signed distance from points to one of the specimen's true (clean) surfaces.

        Parameters
        ----------
        points : (n, 3) array_like
        which : str
            ``"cartilage"`` or ``"bone"`` (layer kinds), ``"surface_a"`` or ``"surface_b"`` (contact).

        Returns
        -------
        (n,) ndarray
            Distance in mm to the analytic surface (extended smoothly past its rim), positive
            on the side its normals point to. Exact to ~1e-12 mm (closest-point Newton
            iteration); ``np.sqrt(np.mean(d**2))`` is the RMS error of a reconstruction.

        Examples
        --------
        A scan with 0.02 mm noise along the normals is 0.02 mm (RMS) off its true surface:

        >>> import tempfile, trimesh
        >>> from cartpipe.apps.synth import generate_specimen
        >>> params = SpecimenParams.create("layer", faces=2000, seed=1, noise_mm=0.02)
        >>> truth = load_truth(generate_specimen(params, tempfile.mkdtemp()))
        >>> cartilage = trimesh.load(truth.path("cartilage"), process=False)
        >>> d = truth.distance_to_true_surface(cartilage.vertices, "cartilage")
        >>> round(float(np.sqrt(np.mean(d**2))), 3)
        0.02
        """
        if which not in self.model.surface_names:
            raise UserError(
                f"{self.kind} specimens have no surface {which!r}", hint=f"use {' or '.join(self.model.surface_names)}"
            )
        return signed_distance(self.model.surface(which), np.asarray(points, dtype=float))

    def gap_at(self, points_on_a) -> np.ndarray:
        """Signed gap along A's normal at points on surface A (contact specimens).

        Returns
        -------
        (n,) ndarray
            mm; negative where A and B interpenetrate, NaN where B's border is passed.
        """
        if self.kind != "contact":
            raise UserError("only contact specimens have a gap", hint="use thickness_at()")
        return self.model.gap_at(points_on_a)

    def contact_truth(self, eps1_mm: float, eps2_mm: float) -> dict:
        """:func:`contact_truth` of this specimen."""
        return contact_truth(self.params, eps1_mm, eps2_mm)


def load_truth(directory) -> SpecimenTruth:
    """Read a specimen folder's ``truth.json``.

    Parameters
    ----------
    directory : str or Path
        A folder written by ``cartpipe synth``.

    Returns
    -------
    SpecimenTruth

    Examples
    --------
    >>> import tempfile
    >>> from cartpipe.apps.synth import generate_specimen
    >>> truth = load_truth(generate_specimen(SpecimenParams.create("layer", faces=2000), tempfile.mkdtemp()))
    >>> round(truth["cartilage_volume"], 2)
    1495.37
    """
    directory = Path(directory)
    path = directory / "truth.json"
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path} not found", hint="point at a folder written by `cartpipe synth`") from None
    return SpecimenTruth(document, directory)
