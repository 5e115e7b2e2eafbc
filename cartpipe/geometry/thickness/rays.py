"""Thickness along normal rays between two open surfaces (Ateshian et al. 1991, Fig. 4).

Thickness at a point of the measured surface (the bone, normally) is the length of the
segment along its normal to the first crossing with the target surface (the cartilage).
A ray that first crosses the measured surface itself (near a thin, curved rim) is not
inside the cartilage: a miss. Forward misses are cast again backwards, which tells a
normal pointing away from the target (hit behind) from a target that is not there.

References
----------
Ateshian G. A., Soslowsky L. J., Mow V. C. (1991). Quantitation of articular surface
topography and cartilage thickness in knee joints using stereophotogrammetry.
J. Biomech. 24(8), 761-776.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.vertex_geometry import vertex_normals

# A ray re-crossing its own surface closer than this to its origin is taken to be
# grazing the faces around its vertex, not passing through the surface elsewhere.
SELF_CLEARANCE_MM = 0.01


@dataclass(frozen=True)
class RayThickness:
    """Per-vertex result of :func:`normal_ray_thickness`.

    Attributes
    ----------
    thickness : (n,) float ndarray
        Distance to the first hit along the ray, NaN where the ray missed.
    hit_face : (n,) int ndarray
        Face of the target surface that was hit, -1 for a miss.
    hit_behind : (n,) bool ndarray
        The forward ray missed but the opposite ray hits the target within the limit:
        the target lies on the wrong side of the vertex (noise at the rim, or an
        inverted normal).
    cast : (n,) bool ndarray
        Vertices that had a normal and so got a ray.
    occluded : (n,) bool ndarray
        The ray crossed the measured surface itself before reaching the target (near
        a thin, curved rim): the segment is not inside the cartilage, so it is a miss.
    """

    thickness: np.ndarray
    hit_face: np.ndarray
    hit_behind: np.ndarray
    cast: np.ndarray
    occluded: np.ndarray

    @property
    def n_rays(self) -> int:
        return int(self.cast.sum())

    @property
    def n_misses(self) -> int:
        return int((self.cast & np.isnan(self.thickness)).sum())


def normal_ray_thickness(vertices, faces, target_vertices, target_faces, *, max_distance=10.0,
                         direction_sign=1.0, caster=None, self_caster=None,
                         check_occlusion=True, normals=None) -> RayThickness:
    """Distance from every vertex along its normal to the first hit on a target surface.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
        Surface the thickness is measured on (the bone, normally).
    faces : (m, 3) int ndarray
        Consistently wound; the normals it implies must point towards the target.
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
        Surface the rays must reach (the cartilage, normally).
    max_distance : float
        Hits farther than this count as misses.
    direction_sign : float or (n,) float ndarray
        +1 casts along the normal, -1 against it (per vertex when an array).
    caster : RayCaster, optional
        A prebuilt caster for the target (reuse it across calls).
    self_caster : RayCaster, optional
        A prebuilt caster for the measured surface itself.
    check_occlusion : bool
        Turn hits into misses when the ray first crosses the measured surface itself
        (farther than :data:`SELF_CLEARANCE_MM` from its origin): Ateshian's segment
        must lie in the cartilage, not pass through the bone.
    normals : (n, 3) float ndarray, optional
        Unit normals of the measured surface (e.g. at a scale,
        :func:`cartpipe.geometry.normals.vertex_normals_at_scale`); default: the raw
        area-weighted vertex normals.

    Returns
    -------
    RayThickness

    Examples
    --------
    A flat bone patch 2 mm under a flat cartilage patch:

    >>> v = np.array([[0., 0, 0], [10, 0, 0], [0, 10, 0]]); f = np.array([[0, 1, 2]])
    >>> r = normal_ray_thickness(v, f, v + [0, 0, 2], f)
    >>> np.round(r.thickness, 9).tolist()
    [2.0, 2.0, 2.0]
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    caster = caster or RayCaster(target_vertices, target_faces)
    if normals is None:
        normals = vertex_normals(vertices, faces)
    directions = np.asarray(normals, dtype=np.float64) * np.reshape(direction_sign, (-1, 1))
    cast = np.linalg.norm(directions, axis=1) > 0
    thickness = np.full(len(vertices), np.nan)
    hit_face = np.full(len(vertices), -1, dtype=np.int64)
    thickness[cast], hit_face[cast] = caster.first_hit(vertices[cast], directions[cast], max_distance)
    # Only the forward misses are re-cast backwards: cheap when the orientation is right,
    # and enough to tell an inverted normal from a missing target.
    missed = np.flatnonzero(cast & (hit_face < 0))
    backward, _ = caster.first_hit(vertices[missed], -directions[missed], max_distance)
    hit_behind = np.zeros(len(vertices), dtype=bool)
    hit_behind[missed] = np.isfinite(backward)
    occluded = np.zeros(len(vertices), dtype=bool)
    if check_occlusion:
        hit = np.flatnonzero(hit_face >= 0)
        self_caster = self_caster or RayCaster(vertices, faces)
        occluded[hit] = _through_itself(self_caster, vertices[hit], directions[hit], thickness[hit], max_distance)
        thickness[occluded], hit_face[occluded] = np.nan, -1
        # A ray cast backwards that crosses the measured surface before the target went through
        # the bone to the cartilage on its other side (the far side of a closed bone, once
        # max_distance exceeds the bone's thickness): no sign of interpenetrating surfaces.
        behind = missed[hit_behind[missed]]
        hit_behind[behind] = ~_through_itself(self_caster, vertices[behind], -directions[behind],
                                              backward[hit_behind[missed]], max_distance)
    return RayThickness(thickness, hit_face, hit_behind, cast, occluded)


def _through_itself(self_caster, origins, directions, distance, max_distance):
    """Whether each ray crosses the measured surface (beyond :data:`SELF_CLEARANCE_MM`) before ``distance``."""
    start = origins + SELF_CLEARANCE_MM * directions
    self_distance, _ = self_caster.first_hit(start, directions, max_distance)
    return self_distance + SELF_CLEARANCE_MM < distance  # NaN compares False


def inverted_components(result: RayThickness, vertex_component: np.ndarray) -> np.ndarray:
    """Components whose rays hit the target more often backwards than forwards.

    Parameters
    ----------
    result : RayThickness
    vertex_component : (n,) int ndarray
        Connected-component label of every vertex.

    Returns
    -------
    (k,) int ndarray
        Labels of the components whose normals point away from the target.

    Examples
    --------
    >>> r = RayThickness(np.array([np.nan, np.nan, 1.0]), np.array([-1, -1, 0]),
    ...                  np.array([True, True, False]), np.ones(3, bool), np.zeros(3, bool))
    >>> inverted_components(r, np.array([0, 0, 1])).tolist()
    [0]
    """
    n = int(vertex_component.max()) + 1 if len(vertex_component) else 0
    forward = np.bincount(vertex_component, weights=np.isfinite(result.thickness), minlength=n)
    behind = np.bincount(vertex_component, weights=result.hit_behind, minlength=n)
    return np.flatnonzero(behind > forward)


def side_wall_hits(values, hit_face, directions, hit_face_normals, wall_angle_deg):
    """Rays that meet the target on a face steeper than ``wall_angle_deg`` to the ray.

    A layer's two surfaces are tilted to each other by its thickness gradient only, so the
    ray along the bone normal meets the articular surface nearly head-on; a face seen
    edge-on is the wall of a tissue flap left under d0, or the rim's edge, and the segment
    to it is not the thickness over the vertex.

    Parameters
    ----------
    values : (n,) float ndarray
        Thickness per ray (NaN for a miss).
    hit_face : (n,) int ndarray
        Target face hit (-1 for a miss).
    directions : (n, 3) float ndarray
        Unit ray directions.
    hit_face_normals : callable
        ``hit_face_normals(face_ids)`` gives the unit normals (at the ray's scale) of those target faces.
    wall_angle_deg : float

    Returns
    -------
    (n,) bool ndarray

    Examples
    --------
    >>> up = np.array([[0., 0, 1], [0, 0, 1]])
    >>> normals = np.array([[0., 0, 1], [1, 0, 0]])
    >>> side_wall_hits(np.array([1.0, 1.0]), np.array([0, 1]), up, lambda f: normals[f], 60.0).tolist()
    [False, True]
    """
    hit = np.flatnonzero(np.isfinite(values) & (hit_face >= 0))
    cosine = np.abs(np.einsum("ij,ij->i", hit_face_normals(hit_face[hit]), directions[hit]))
    side_wall = np.zeros(len(values), dtype=bool)
    side_wall[hit] = cosine < np.cos(np.radians(wall_angle_deg))
    return side_wall
