"""First-hit ray queries against a triangle mesh: a BVH finds the face, the distance is float64.

Two tracers, with the same results up to which of two faces sharing an edge is hit:

* libigl's AABB tree (``igl.AABB.intersect_ray_first``), float64, on every platform;
* Embree (through ``embreex``), float32, 3x faster per ray, used where embreex is
  installed (:mod:`cartpipe.geometry.accelerators`). The mesh is shifted to its
  bounding-box centre before the conversion, so float32 rounding is relative to the
  mesh size rather than to a far-away scanner origin (hip CT data sits ~850 mm from it).

Either way every reported distance is recomputed in float64 from the hit triangle's
plane, so the only effect of the tracer left is *which* triangle is hit near an edge.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.accelerators import optional_module

# Rays start this far behind their origin so that a surface passing exactly through
# the origin (cartilage meeting the bone at the rim) is still hit, at distance ~0,
# instead of slipping past by float32 rounding.
ORIGIN_BACKOFF_MM = 1e-3
# libigl's tracer also casts every ray from three origins this far across it (relative to
# the mesh size, at least 1 mm): far above float64 rounding, far below any mesh feature.
PERTURBATION_RELATIVE = 1e-9


def _across(directions):
    """Two unit vectors perpendicular to each (unit) direction and to each other, as (2, k, 3)."""
    helper = np.where(np.abs(directions[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    first = np.cross(directions, helper)
    first /= np.maximum(np.linalg.norm(first, axis=1, keepdims=True), np.finfo(float).tiny)
    return np.stack([first, np.cross(directions, first)])


class RayCaster:
    """Casts rays at one triangle mesh and reports the first hit of each.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Examples
    --------
    >>> caster = RayCaster(np.array([[0., 0, 1], [1, 0, 1], [0, 1, 1]]), np.array([[0, 1, 2]]))
    >>> distance, face = caster.first_hit(np.array([[0.2, 0.2, 0.]]), np.array([[0., 0, 1]]))
    >>> round(float(distance[0]), 12), int(face[0])
    (1.0, 0)
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        embreex = optional_module("embreex")
        self._trace = self._embree_tracer() if embreex is not None else self._libigl_tracer()

    def _embree_tracer(self):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        centre = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
        scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=scene, vertices=(self.vertices - centre).astype(np.float32),
                     indices=self.faces.astype(np.int32))

        def trace(start, directions, limit):
            # float32 slack on the search limit; the exact limit is applied after refinement.
            limit = np.full(len(start), min(limit * (1 + 1e-5) + 1e-4, np.finfo(np.float32).max), np.float32)
            result = scene.run((start - centre).astype(np.float32), directions.astype(np.float32),
                               dists=limit, output=1)
            return np.asarray(result["primID"], dtype=np.int64), np.asarray(result["tfar"], dtype=np.float64)

        return trace

    def _libigl_tracer(self):
        import igl

        vertices, faces = np.ascontiguousarray(self.vertices), np.ascontiguousarray(self.faces)
        tree = igl.AABB()
        tree.init(vertices, faces)

        # libigl's ray-triangle test is not watertight: a ray through a vertex or along an
        # edge can slip between the faces there (it missed 2 of 537 hits, and found a far
        # wall instead of the surface at the origin for 36 more, on a 2.5k-face solid whose
        # rays start at its own vertices). Embree's test is watertight. So each ray is also
        # cast from three origins shifted by PERTURBATION_RELATIVE of the mesh size across
        # it, and the nearest hit of the four is kept: a shifted ray through the same spot
        # crosses a face interior, and its face's plane gives the exact distance below.
        size = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 0.0
        shift = PERTURBATION_RELATIVE * max(size, 1.0)

        def cast(start, directions, limit):
            face, distance, _ = tree.intersect_ray_first(vertices, faces, np.ascontiguousarray(start),
                                                        np.ascontiguousarray(directions), min_t=limit)
            face = np.asarray(face, dtype=np.int64)
            return face, np.where(face >= 0, np.asarray(distance, dtype=np.float64), np.inf)

        def trace(start, directions, limit):
            # Slack on the limit as for Embree: the exact limit is applied after refinement.
            limit = limit * (1 + 1e-9) + 1e-9
            face, distance = cast(start, directions, limit)
            across = _across(directions)
            for angle in (0.0, 2.0 * np.pi / 3, 4.0 * np.pi / 3):
                offset = shift * (np.cos(angle) * across[0] + np.sin(angle) * across[1])
                other_face, other = cast(start + offset, directions, limit)
                nearer = other < distance
                face[nearer], distance[nearer] = other_face[nearer], other[nearer]
            return face, distance

        return trace

    def first_hit(self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf):
        """Distance along each ray to the first triangle it crosses.

        Parameters
        ----------
        origins : (k, 3) float ndarray
        directions : (k, 3) float ndarray
            Unit vectors.
        max_distance : float
            Hits farther than this are reported as misses.

        Returns
        -------
        distance : (k,) float ndarray
            NaN for a miss; >= 0 otherwise (a hit within :data:`ORIGIN_BACKOFF_MM`
            behind the origin counts as distance 0).
        face : (k,) int ndarray
            Index of the hit triangle, -1 for a miss.
        """
        origins = np.asarray(origins, dtype=np.float64)
        directions = np.asarray(directions, dtype=np.float64)
        start = origins - ORIGIN_BACKOFF_MM * directions
        face, traced = self._trace(start, directions, max_distance + ORIGIN_BACKOFF_MM)
        hit = face >= 0
        distance = np.full(len(origins), np.nan)
        distance[hit] = self._refine(start[hit], directions[hit], face[hit], traced[hit])
        distance -= ORIGIN_BACKOFF_MM
        too_far = hit & ~(distance <= max_distance)
        face[too_far] = -1
        distance[too_far] = np.nan
        np.maximum(distance, 0.0, out=distance)  # NaN stays NaN
        return distance, face

    def _refine(self, start, directions, face, traced_distance):
        """Ray-plane distance in float64; the tracer's value where the ray grazes the plane.

        The planes are those of the hit faces only (the same numbers as for all faces at
        once): most rays of an occlusion test hit nothing, so most faces need none.
        """
        corners = self.faces[face]
        point = self.vertices[corners[:, 0]]
        normal = np.cross(self.vertices[corners[:, 1]] - point, self.vertices[corners[:, 2]] - point)
        denominator = np.einsum("ij,ij->i", directions, normal)
        numerator = np.einsum("ij,ij->i", point - start, normal)
        grazing = np.abs(denominator) <= 1e-9 * np.linalg.norm(normal, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = numerator / denominator
        return np.where(grazing, traced_distance, exact)
