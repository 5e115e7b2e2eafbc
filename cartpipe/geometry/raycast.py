"""First-hit ray queries against a triangle mesh: a BVH finds the face, the distance is float64.

Two tracers, with the same results up to which of two faces sharing an edge is hit:

* libigl's AABB tree (``igl.AABB.intersect_ray_first``), float64, on every platform, made
  watertight where it matters (:class:`_WatertightLibigl`, with
  :func:`cartpipe.geometry.watertight_ray.first_crossings`);
* Embree (through ``embreex``), float32, 3x faster per ray, used where embreex is
  installed (:mod:`cartpipe.geometry.accelerators`). The mesh is shifted to its
  bounding-box centre before the conversion, so float32 rounding is relative to the
  mesh size rather than to a far-away scanner origin (hip CT data sits ~850 mm from it).

Either way every reported distance is recomputed in float64 from the hit triangle's
plane, so the only effect of the tracer left is *which* triangle is hit near an edge, and
one of measure zero: a ray that only touches the surface at an edge or vertex (in and out
at once, e.g. along the bone normal from the rim vertex where the cartilage ends) is passed
over by the libigl tracer and reported by Embree as a hit on one of the faces there, at
the same distance.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.accelerators import optional_module
from cartpipe.geometry.topology import boundary_edge_mask
from cartpipe.geometry.watertight_ray import first_crossings

# Rays start this far behind their origin so that a surface passing exactly through
# the origin (cartilage meeting the bone at the rim) is still hit, at distance ~0,
# instead of slipping past by float32 rounding.
ORIGIN_BACKOFF_MM = 1e-3
# libigl's tracer also casts every ray from an origin this far across it (relative to the
# mesh size, at least 1 mm): far above float64 rounding, far below any mesh feature.
PERTURBATION_RELATIVE = 1e-9
# A libigl hit this close to an edge of its triangle (barycentric coordinate) may be a tie
# with the neighbouring triangles, so it is decided by the watertight test.
EDGE_BARYCENTRIC = 1e-7
# A ray that only touches the surface (watertight_ray's net count 0) is cast again from
# this far past the touch (relative to the mesh size, at least 1 mm), at most this often.
TOUCH_STEP_RELATIVE = 1e-6
TOUCH_ROUNDS = 4
# libigl's hit distances are good to ~1e-9 of the mesh size only (6e-8 mm off on a 40 mm
# mesh), so a crossing up to this far past its hit may still be the one it found.
LIBIGL_DISTANCE_RELATIVE = 1e-7
# Doubtful rays are decided this many at a time.
DOUBT_BATCH = 20_000


def _across(directions):
    """Two unit vectors perpendicular to each (unit) direction and to each other, as (2, k, 3)."""
    helper = np.where(np.abs(directions[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    first = np.cross(directions, helper)
    first /= np.maximum(np.linalg.norm(first, axis=1, keepdims=True), np.finfo(float).tiny)
    return np.stack([first, np.cross(directions, first)])


class _WatertightLibigl:
    """libigl's AABB tree made watertight where its first hit may be wrong.

    libigl's ray-triangle test is not watertight: a ray through a vertex or along an edge
    can slip between the faces there (it missed 2 of 537 hits, and found a far wall instead
    of the surface at the origin for 36 more, on a 2.5k-face solid whose rays start at its
    own vertices), and where it does hit such a point it returns one of the faces there,
    entering or leaving. So every ray is also cast from an origin PERTURBATION_RELATIVE of
    the mesh size across it, which passes such a point through a face interior. Where the
    two casts disagree, or the hit is within EDGE_BARYCENTRIC of an edge, the ray is decided
    exactly by :func:`cartpipe.geometry.watertight_ray.first_crossings` on the faces around
    both hits: the first point where it crosses the surface or meets its border, a touch
    (in and out at once) not counting as one. A ray whose first hit was such a touch is
    cast again past it.
    """

    def __init__(self, tree, vertices, faces):
        self.tree, self.vertices, self.faces = tree, vertices, faces
        size = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 0.0
        self.scale = max(size, 1.0)
        self._vertex_faces = None
        self._border_edges = None

    def _cast(self, start, directions, limit):
        face, distance, barycentric = self.tree.intersect_ray_first(
            self.vertices, self.faces, np.ascontiguousarray(start), np.ascontiguousarray(directions), min_t=limit)
        face = np.asarray(face, dtype=np.int64)
        return face, np.where(face >= 0, np.asarray(distance, dtype=np.float64), np.inf), np.asarray(barycentric)

    def _faces_around(self, rays, triangles):
        """(ray, face) pairs: each ray with every face at a vertex of its triangles (-1: none)."""
        if self._vertex_faces is None:
            flat = self.faces.ravel()
            self._vertex_faces = (np.r_[0, np.cumsum(np.bincount(flat, minlength=len(self.vertices)))],
                                  np.argsort(flat, kind="stable") // 3)
        pointer, face_of = self._vertex_faces
        corners = np.where(triangles[:, :, None] >= 0, self.faces[np.maximum(triangles, 0)], -1).reshape(len(rays), -1)
        owner = np.repeat(rays, corners.shape[1])
        corners = corners.ravel()
        owner, corners = owner[corners >= 0], corners[corners >= 0]
        counts = pointer[corners + 1] - pointer[corners]
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        pairs = np.unique(np.repeat(owner, counts) * len(self.faces) + face_of[np.repeat(pointer[corners], counts) + within])
        return pairs // len(self.faces), pairs % len(self.faces)

    def border_edges(self):
        """(m, 3) bool: face edges AB, BC, CA that no other face shares (the surface's border)."""
        if self._border_edges is None:  # boundary_edge_mask's rows are corner-major
            self._border_edges = boundary_edge_mask(self.faces).reshape(3, -1).T
        return self._border_edges

    def trace(self, start, directions, limit):
        # Slack on the limit as for Embree: the exact limit is applied after refinement.
        limit = limit * (1 + 1e-9) + 1e-9
        tolerance, step = 1e-9 * self.scale, TOUCH_STEP_RELATIVE * self.scale
        across = _across(directions)
        shift = PERTURBATION_RELATIVE * self.scale * (np.cos(1.0) * across[0] + np.sin(1.0) * across[1])
        face = np.full(len(start), -1, dtype=np.int64)
        distance = np.full(len(start), np.inf)
        advance = np.zeros(len(start))
        active = np.arange(len(start))
        for _ in range(TOUCH_ROUNDS):
            origin = start[active] + advance[active, None] * directions[active]
            raw_face, raw, barycentric = self._cast(origin, directions[active], limit)
            shifted_face, _, _ = self._cast(origin + shift[active], directions[active], limit)
            # (libigl leaves the barycentric coordinates of a miss uninitialised)
            u, v = np.where(raw_face[:, None] >= 0, barycentric[:, :2], 1.0 / 3.0).T
            near_edge = (raw_face >= 0) & (np.minimum(np.minimum(u, v), 1.0 - u - v) < EDGE_BARYCENTRIC)
            doubt = near_edge | (raw_face != shifted_face)
            plain = active[~doubt]
            face[plain], distance[plain] = raw_face[~doubt], advance[plain] + raw[~doubt]
            rows = np.flatnonzero(doubt)
            if not len(rows):
                return face, distance
            # Only crossings up to libigl's own hit are certain to be first.
            trusted = np.minimum(raw[rows] + LIBIGL_DISTANCE_RELATIVE * self.scale, limit - advance[active[rows]])
            found, along = np.full(len(rows), -1, dtype=np.int64), np.full(len(rows), np.inf)
            for lo in range(0, len(rows), DOUBT_BATCH):  # ~30 candidate faces a ray: bounded memory
                batch = rows[lo:lo + DOUBT_BATCH]
                pair_ray, pair_face = self._faces_around(np.arange(len(batch)),
                                                         np.stack([raw_face[batch], shifted_face[batch]], 1))
                found[lo:lo + len(batch)], along[lo:lo + len(batch)] = first_crossings(
                    self.vertices, self.faces, origin[batch], directions[active[batch]], pair_ray, pair_face,
                    trusted[lo:lo + len(batch)], tolerance, self.border_edges())
            decided = (found >= 0) | (raw_face[rows] < 0)
            done = active[rows[decided]]
            face[done], distance[done] = found[decided], advance[done] + along[decided]
            # libigl's hit was a touch: look again past it.
            again = rows[~decided]
            active = active[again]
            advance[active] += raw[again] + step
            if not len(active):
                return face, distance
        return face, distance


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
        return _WatertightLibigl(tree, vertices, faces).trace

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
