"""Scan-like triangulations of analytic surfaces, with optional scan artifacts.

A scan is built in the parameter plane: a randomly rotated, strongly jittered hexagonal
point set (irregular connectivity, about a third of the vertices not 6-valent, yet no two
points closer than 0.2 spacing), points placed exactly on the rim and around hole
outlines, a constrained Delaunay triangulation by Shewchuk's Triangle, and finally the map
to 3-D. Artifacts are added on top: Gaussian noise along the analytic
normal, elliptic holes, loose fragments and a band of "other tissue" lifting the rim.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from cartpipe.errors import UserError
from cartpipe.geometry.triangulate import triangulate
from cartpipe.meshio import atomic_write
from cartpipe.apps.synth.geometry import EllipseDomain, domain_parameter_area, polar_coordinates, polar_quadrature

# Lattice points move by at most this fraction of the spacing, so no two come closer than
# (1 - 2 x 0.4) = 0.2 spacing: the Delaunay connectivity is irregular (about 36 % of the
# vertices are not 6-valent; at 0.3 it is 9 %), yet the smallest angles stay above ~10 deg.
_JITTER_FRACTION = 0.4
# Interior points keep this fraction of the spacing away from rim and hole outlines,
# whose own points sit exactly on the curve.
_OUTLINE_CLEARANCE = 0.5
# A hole keeps this far (mm) from the rim and from other holes, beyond its own radius.
_HOLE_CLEARANCE_MM = 2.0
# At least this many triangles across a fragment's radius.
_FRAGMENT_MIN_RINGS = 3


@dataclass
class ScanSurface:
    """What to triangulate for one scan of a specimen.

    Attributes
    ----------
    name : str
        File stem (``cartilage``, ``bone``, ``surface_a``, ``surface_b``).
    surface : EllipsoidSurface or OffsetSurface
        The true surface.
    domain : EllipseDomain or GrownDomain
        The scanned part of the parameter plane.
    lift : callable or None
        ``lift(p, q, sample) -> (n, 3)`` extra vertex displacement in mm (the "other
        tissue" artifact); None for none.
    """

    name: str
    surface: object
    domain: object
    lift: Callable | None = None


@dataclass
class EllipticHole:
    """A hole in the parameter plane: the points ``center + axes @ (cos t, sin t)``.

    Attributes
    ----------
    center : (2,) ndarray
    axes : (2, 2) ndarray
        Maps the unit disk onto the hole (columns are the parameter-space semi-axes).
    """

    center: np.ndarray
    axes: np.ndarray

    def unit_disk_radius(self, points: np.ndarray) -> np.ndarray:
        """Radius of ``points`` (n, 2) in the hole's unit-disk coordinates (< 1 inside)."""
        return np.linalg.norm((points - self.center) @ np.linalg.inv(self.axes).T, axis=1)


def _hex_lattice(domain, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Jittered hexagonal points covering a domain's bounding disk, random rotation and shift."""
    phi = np.linspace(0.0, 2.0 * np.pi, 512, endpoint=False)
    reach = float(np.max(domain.radius(phi))) + 2.0 * spacing
    rows = int(np.ceil(reach / (spacing * np.sqrt(3.0) / 2.0)))
    cols = int(np.ceil(reach / spacing)) + 1
    j, i = np.meshgrid(np.arange(-rows, rows + 1), np.arange(-cols, cols + 1), indexing="ij")
    points = np.stack([(i + 0.5 * (j % 2)) * spacing, j * spacing * np.sqrt(3.0) / 2.0], axis=-1).reshape(-1, 2)
    points += rng.uniform(-0.5, 0.5, 2) * spacing
    angle = rng.uniform(0.0, np.pi / 3.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    points = points @ rotation.T
    # Uniform jitter within a disk (radius by sqrt of a uniform variate).
    jitter_radius = _JITTER_FRACTION * spacing * np.sqrt(rng.uniform(size=len(points)))
    jitter_angle = rng.uniform(0.0, 2.0 * np.pi, len(points))
    points += np.stack([np.cos(jitter_angle), np.sin(jitter_angle)], axis=-1) * jitter_radius[:, None]
    return points + domain.center


def _closed_curve_points(curve: Callable, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Points at equal arc-length steps of about ``spacing`` along a closed curve.

    ``curve(t)`` maps ``t`` in [0, 2 pi) to (n, 2) points; the start is random so that the
    two scans of a specimen do not share rim points.
    """
    t = np.linspace(0.0, 2.0 * np.pi, 4097)
    dense = curve(t)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    count = max(8, int(round(arc[-1] / spacing)))
    wanted = (rng.uniform() + np.arange(count)) * (arc[-1] / count)
    return curve(np.interp(wanted, arc, t))


def _rim_curve(domain) -> Callable:
    def curve(phi):
        r = domain.radius(phi)
        return domain.center + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)

    return curve


def triangulate_domain(domain, spacing: float, rng: np.random.Generator, holes=()) -> tuple[np.ndarray, np.ndarray]:
    """Irregular constrained Delaunay triangulation of a star-shaped parameter domain.

    Parameters
    ----------
    domain : EllipseDomain or GrownDomain
    spacing : float
        Target point spacing in parameter units.
    rng : numpy.random.Generator
    holes : sequence of EllipticHole, optional
        Regions left open; each must lie inside the domain, clear of the rim.

    Returns
    -------
    params : (n, 2) ndarray
        Vertex parameters; rim and hole-outline vertices lie exactly on their curves.
    faces : (m, 3) int ndarray
        Triangles, counter-clockwise in the parameter plane.

    Examples
    --------
    >>> params, faces = triangulate_domain(EllipseDomain((0, 0), (1.0, 1.0)), 0.1, np.random.default_rng(0))
    >>> 600 < len(faces) < 800
    True
    """
    outlines = [_closed_curve_points(_rim_curve(domain), spacing, rng)]
    for hole in holes:
        outlines.append(
            _closed_curve_points(
                lambda t, h=hole: h.center + np.stack([np.cos(t), np.sin(t)], -1) @ h.axes.T, spacing, rng
            )
        )

    interior = _hex_lattice(domain, spacing, rng)
    rho, phi = polar_coordinates(domain, interior[:, 0], interior[:, 1])
    # The border radius interpolated from a fine table: its error (~1e-7) is far below the
    # clearance, and a GrownDomain's exact radius costs a surface evaluation per point.
    table_phi = np.linspace(-np.pi, np.pi, 8193)
    border = np.interp(phi, table_phi, domain.radius(table_phi))
    keep = rho < border - _OUTLINE_CLEARANCE * spacing
    for hole in holes:
        smallest_semi_axis = np.min(np.linalg.svd(hole.axes, compute_uv=False))
        keep &= hole.unit_disk_radius(interior) > 1.0 + _OUTLINE_CLEARANCE * spacing / smallest_semi_axis
    interior = interior[keep]

    segments, start = [], 0
    for outline in outlines:
        index = start + np.arange(len(outline))
        segments.append(np.stack([index, np.roll(index, -1)], axis=1))
        start += len(outline)
    points = np.concatenate(outlines + [interior])
    hole_points = np.array([hole.center for hole in holes]) if holes else None
    # 'p': constrained by the outlines; 'Q': quiet; no quality switches, so Triangle adds no
    # Steiner points (outlines never cross) and every vertex is one of ours.
    result_points, triangles = triangulate(points, np.concatenate(segments), "pQ", holes=hole_points)
    if len(result_points) != len(points):
        raise RuntimeError("Triangle inserted points: the rim and hole outlines must not cross")
    return result_points, triangles


def _tangent_frame(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents completing each unit normal to a right-handed frame."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    first = np.cross(normals, helper)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    return first, np.cross(normals, first)


def _parameter_scale_mm(surface, domain) -> float:
    """Mean mm per parameter unit over a domain (square root of the area ratio)."""
    p, q, w = polar_quadrature(domain, 12)
    return float(np.sqrt(np.sum(w * surface.evaluate(p, q).area_element) / np.sum(w)))


def place_holes(surface, domain, count: int, radius_range_mm, spacing_mm: float, rng) -> list[EllipticHole]:
    """Random elliptic holes of realistic size, clear of the rim and of each other.

    Each hole is an ellipse in the tangent plane with a semi-axis drawn from
    ``radius_range_mm`` (but at least two mesh spacings, so a coarse mesh still shows it),
    an aspect ratio in [0.5, 1] and a random direction, mapped to the parameter plane by the
    local Jacobian.

    Parameters
    ----------
    surface, domain
        The scan's true surface and parameter domain.
    count : int
    radius_range_mm : (float, float)
    spacing_mm : float
        The scan's mean vertex spacing.
    rng : numpy.random.Generator

    Returns
    -------
    list of EllipticHole

    Raises
    ------
    UserError
        If ``count`` holes do not fit.
    """
    holes, centers_mm, radii_mm = [], [], []
    candidates = 0
    while len(holes) < count:
        candidates += 1
        if candidates > 200 * count:
            raise UserError(
                f"cannot fit {count} holes {_HOLE_CLEARANCE_MM:g} mm clear of the rim and of each other",
                hint="ask for fewer holes",
            )
        # Candidate centre: spread over the inner 80 % of the domain (uniform for a disk).
        phi = rng.uniform(0.0, 2.0 * np.pi)
        rho = 0.8 * float(domain.radius(np.array([phi]))[0]) * np.sqrt(rng.uniform())
        p = np.array([domain.center[0] + rho * np.cos(phi)])
        q = np.array([domain.center[1] + rho * np.sin(phi)])
        radius = max(rng.uniform(*radius_range_mm), 2.0 * spacing_mm)
        s = surface.evaluate(p, q)
        # Distance to the rim along the ray from the domain centre, in mm (first order).
        radial_speed = np.linalg.norm(s.d_p[0] * np.cos(phi) + s.d_q[0] * np.sin(phi))
        rim_distance = (float(domain.radius(np.array([phi]))[0]) - rho) * radial_speed
        if rim_distance < radius + _HOLE_CLEARANCE_MM:
            continue
        if any(np.linalg.norm(s.points[0] - c) < radius + r + _HOLE_CLEARANCE_MM for c, r in zip(centers_mm, radii_mm)):
            continue
        first, second = (v[0] for v in _tangent_frame(s.normals))
        angle = rng.uniform(0.0, np.pi)
        along = np.cos(angle) * first + np.sin(angle) * second
        across = np.cross(s.normals[0], along)
        semi_axes_mm = np.stack([radius * along, radius * rng.uniform(0.5, 1.0) * across], axis=1)
        jacobian = np.stack([s.d_p[0], s.d_q[0]], axis=1)
        axes = np.linalg.lstsq(jacobian, semi_axes_mm, rcond=None)[0]
        holes.append(EllipticHole(center=np.array([p[0], q[0]]), axes=axes))
        centers_mm.append(s.points[0])
        radii_mm.append(radius)
    return holes


def make_fragments(surface, domain, count: int, scan, spacing_mm: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Loose pieces of debris floating in front of the scanned surface.

    Each fragment is a slightly domed, irregularly triangulated disk with a radius drawn
    from ``scan.fragment_radius_range_mm``, tilted up to 35 degrees from the local tangent
    plane and floating ``scan.fragment_distance_range_mm`` off the surface along its normal
    (plus the drop of its tilted edge, so that no fragment touches the surface).

    Returns
    -------
    vertices : (n, 3) ndarray
    faces : (m, 3) int ndarray
        Oriented like the surface (normals roughly along its normals).
    """
    all_vertices, all_faces, offset = [], [], 0
    unit_disk = EllipseDomain((0.0, 0.0), (1.0, 1.0))
    for _ in range(count):
        phi = rng.uniform(0.0, 2.0 * np.pi)
        rho = float(domain.radius(np.array([phi]))[0]) * np.sqrt(rng.uniform())
        s = surface.evaluate(
            np.array([domain.center[0] + rho * np.cos(phi)]), np.array([domain.center[1] + rho * np.sin(phi)])
        )
        normal = s.normals[0]
        tilt_axis = _tangent_frame(s.normals)[0][0]
        tilt = np.radians(rng.uniform(-35.0, 35.0))
        # Rodrigues rotation of the normal about a tangent: the fragment's own normal.
        up = normal * np.cos(tilt) + np.cross(tilt_axis, normal) * np.sin(tilt)
        first, second = (v[0] for v in _tangent_frame(up[None, :]))
        radius = rng.uniform(*scan.fragment_radius_range_mm)
        clearance = rng.uniform(*scan.fragment_distance_range_mm) + radius * abs(np.sin(tilt))
        center = s.points[0] + clearance * normal
        uv, faces = triangulate_domain(unit_disk, min(spacing_mm / radius, 1.0 / _FRAGMENT_MIN_RINGS), rng)
        dome = 0.15 * radius * (1.0 - np.sum(uv * uv, axis=1))
        vertices = center + radius * (uv[:, :1] * first + uv[:, 1:] * second) + dome[:, None] * up
        all_vertices.append(vertices)
        all_faces.append(faces + offset)
        offset += len(vertices)
    if not all_vertices:
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int64)
    return np.concatenate(all_vertices), np.concatenate(all_faces)


def scan_mesh(scan_surface: ScanSurface, scan, rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    """Triangulate one scan of a specimen with the artifacts ``scan`` asks for.

    Parameters
    ----------
    scan_surface : ScanSurface
    scan : ScanOptions
        ``faces`` (approximate triangle count of the surface; fragments come on top) and
        the artifact switches (noise, holes, fragments; overhang and tissue are already in
        ``scan_surface``'s domain and lift).
    rng : numpy.random.Generator

    Returns
    -------
    mesh : trimesh.Trimesh
        Normals out of the tissue (face winding agrees with the analytic normals).
    facts : dict
        Counts and the mean spacing, for the specimen's ``truth.json``.
    """
    surface, domain = scan_surface.surface, scan_surface.domain
    # A triangulated disk has about two triangles per vertex; a hexagonal lattice of spacing
    # h holds 2 / (sqrt(3) h^2) points per unit area.
    spacing = np.sqrt(4.0 * domain_parameter_area(domain) / (np.sqrt(3.0) * scan.faces))
    spacing_mm = spacing * _parameter_scale_mm(surface, domain)

    holes = place_holes(surface, domain, scan.holes, scan.hole_radius_range_mm, spacing_mm, rng)
    params, faces = triangulate_domain(domain, spacing, rng, holes)
    sample = surface.evaluate(params[:, 0], params[:, 1])
    vertices = sample.points
    if scan_surface.lift is not None:
        vertices = vertices + scan_surface.lift(params[:, 0], params[:, 1], sample)
    if scan.noise_mm > 0:
        vertices = vertices + rng.normal(0.0, scan.noise_mm, len(vertices))[:, None] * sample.normals
    # Counter-clockwise parameter triangles face along dS/dp x dS/dq; flip them where the
    # tissue's outward normal is the other way (a concave scan such as contact surface B).
    handedness = np.sum(np.cross(sample.d_p[:1], sample.d_q[:1]) * sample.normals[:1])
    if handedness < 0:
        faces = faces[:, ::-1]

    fragment_vertices, fragment_faces = make_fragments(surface, domain, scan.fragments, scan, spacing_mm, rng)
    mesh = trimesh.Trimesh(
        vertices=np.concatenate([vertices, fragment_vertices]),
        faces=np.concatenate([faces, fragment_faces + len(vertices)]),
        process=False,
    )
    facts = {
        "faces": int(len(mesh.faces)),
        "vertices": int(len(mesh.vertices)),
        "surface_faces": int(len(faces)),
        "holes": len(holes),
        "fragments": int(scan.fragments),
        "mean_spacing_mm": float(spacing_mm),
    }
    return mesh, facts


def write_ply(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write ``mesh`` as binary little-endian PLY (float32 coordinates), atomically."""
    with atomic_write(path, "wb") as stream:
        stream.write(trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
