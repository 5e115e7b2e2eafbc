"""The patch over one hole: Wang & Oliveira's plane-fit patch, and the fairing fallback (Liepa 2003).

Method: docs/methods/hole-filling.md#the-patch

References: see :mod:`cartpipe.geometry.hole_filling`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_areas, vector_area
from cartpipe.geometry.hole_filling.polygons import border_problem, corner_angles, signed_area, triangle_min_angles
from cartpipe.geometry.triangulate import triangulate

PLANE_FIT = "plane-fit"
FAIRING_DEVELOPED = "fairing-developed"
FAIRING_CIRCLE = "fairing-circle"
# Past 45 degrees a height field over the plane stretches triangles by more than
# sqrt(2) and extrapolates poorly; the fairing fallback does better there.
MAX_PLANE_FIT_SLOPE = 1.0
# Triangulations tried per hole when lifting breaks the area or angle limit.
PLANE_FIT_ATTEMPTS = 4
# Floor of a cotangent weight in the fairing Laplacian (cot 89.9 degrees ~ 0.002).
MIN_COTANGENT_WEIGHT = 1e-3
# Steiner points allowed per triangle of the largest allowed size, four times what
# a quality mesh of the hole needs.
STEINER_PER_TRIANGLE = 8
# Triangle guarantees termination for minimum angles up to about 33.8 degrees.
TRIANGLE_MAX_ANGLE_DEG = 33.8


@dataclass(frozen=True)
class Patch:
    """Triangles numbered like Triangle's output: 0..k-1 the loop, k.. the new vertices."""

    triangles: np.ndarray
    new_vertices: np.ndarray
    method: str
    reason: str


def _quality_triangulation(polygon, max_area, min_angle_deg):
    """Triangle on a polygon, adding no border vertices; -> (new 2-D points, triangles) or None."""
    k = len(polygon)
    segments = np.c_[np.arange(k), (np.arange(k) + 1) % k]
    angle = min(min_angle_deg, TRIANGLE_MAX_ANGLE_DEG)
    area = abs(signed_area(polygon))
    # A quality mesh needs about 2 area / max_area vertices; the cap (S) guarantees
    # that Triangle stops even where the border makes the angle target unreachable.
    steiner = int(STEINER_PER_TRIANGLE * area / max_area) + k
    # 'Y': no Steiner points on the border, so the patch meets the mesh edge to edge.
    points, triangles = triangulate(polygon, segments, f"pYQq{angle:.6f}a{max_area:.12f}S{steiner}")
    if len(points) < k or not np.array_equal(points[:k], polygon):
        return None
    return points[k:], triangles


def plane_fit_patch(vertices, faces, loop, seam_faces, surface, max_area, min_angle_deg):
    """The Wang & Oliveira patch, or a string saying why the projection cannot be used."""
    polygon = surface.to_plane(vertices[loop])[:, :2]
    problem = border_problem(polygon)
    if problem:
        return f"border projected on the fitting plane {problem} (the surface folds over the plane)"
    seam = surface.to_plane(vertices[faces[seam_faces]].reshape(-1, 3))[:, :2].reshape(-1, 3, 2)
    edge1, edge2 = seam[:, 1] - seam[:, 0], seam[:, 2] - seam[:, 0]
    if np.any(edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0] <= 0):
        return "triangles on the border fold over the fitting plane"
    slope = surface.max_slope(np.vstack([polygon, polygon.mean(axis=0, keepdims=True)]))
    if slope > MAX_PLANE_FIT_SLOPE:
        return f"the surface rises {math.degrees(math.atan(slope)):.0f} degrees over the fitting plane"
    # Lifting stretches the plane by up to sqrt(1 + slope^2): tighten area and angle to match.
    stretch = math.sqrt(1.0 + slope**2)
    plane_area = max_area / stretch
    angle = math.degrees(math.atan(math.tan(math.radians(min_angle_deg)) * stretch))
    border = vertices[loop]
    for _ in range(PLANE_FIT_ATTEMPTS):
        triangulated = _quality_triangulation(polygon, plane_area, angle)
        if triangulated is None:
            return "Triangle changed the border"
        new_uv, triangles = triangulated
        lifted = surface.lift(new_uv)
        points = np.vstack([border, lifted])
        # Border vertices sit off the fitted surface by its residual (noise), which
        # tilts the triangles on the border; tighten once more where that shows.
        largest = float(triangle_areas(points, triangles).max())
        smallest_angle = float(triangle_min_angles(points, triangles).min())
        if largest <= max_area and smallest_angle >= min_angle_deg:
            break
        plane_area *= min(0.95, 0.98 * max_area / largest)
        angle = min(angle + 1.0, TRIANGLE_MAX_ANGLE_DEG)
    return Patch(triangles, lifted, PLANE_FIT, "")


def _developed_border(vertices, loop, ring_faces):
    """The hole border unrolled into the plane with its own edge lengths and turning angles.

    The hole's corner at a border vertex is what its faces leave of 2 pi; the
    turns are shifted by one common amount so they add up to 2 pi (the surface's
    curvature over the hole, by Gauss-Bonnet), and the small closing gap is spread
    along the border.
    """
    points = vertices[loop]
    lengths = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    face_angle = np.bincount(ring_faces.ravel(), weights=corner_angles(vertices, ring_faces).ravel(),
                             minlength=len(vertices))[loop]
    turn = face_angle - np.pi  # pi minus the hole's corner angle (2 pi - face_angle)
    turn += (2.0 * np.pi - turn.sum()) / len(loop)
    heading = -np.cumsum(turn)  # clockwise, like the hole seen from the front
    steps = lengths[:, None] * np.c_[np.cos(heading), np.sin(heading)]
    walked = np.cumsum(steps, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(lengths)[:-1]]) / lengths.sum()
    return np.vstack([[0.0, 0.0], walked[:-1]]) - np.outer(arc, walked[-1])


def _circle_border(vertices, loop):
    """The hole border on a circle, by arc length, clockwise."""
    points = vertices[loop]
    lengths = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    theta = -2.0 * np.pi * np.concatenate([[0.0], np.cumsum(lengths)[:-1]]) / lengths.sum()
    return lengths.sum() / (2.0 * np.pi) * np.c_[np.cos(theta), np.sin(theta)]


def fairing_patch(vertices, loop, ring_faces, max_area, min_angle_deg, reason):
    """Triangulate the hole in a 2-D domain, then place new vertices by bilaplacian fairing.

    The domain is the developed border when that is a simple clockwise polygon,
    else a circle (always valid). Triangle's counter-clockwise triangles on a
    clockwise border come out with the surface's orientation.
    """
    domain, method = _developed_border(vertices, loop, ring_faces), FAIRING_DEVELOPED
    if border_problem(domain):
        domain, method = _circle_border(vertices, loop), FAIRING_CIRCLE
    points = vertices[loop]
    fan = np.c_[np.zeros(len(loop) - 2, dtype=np.int64), np.arange(1, len(loop) - 1), np.arange(2, len(loop))]
    # The fan's vector area is that of any surface spanning the border: the domain is
    # scaled so that its triangles come out about max_area in 3-D.
    spanning_area = max(float(np.linalg.norm(vector_area(points, fan))), np.finfo(float).tiny)
    triangulated = _quality_triangulation(domain, max_area * -signed_area(domain) / spanning_area, min_angle_deg)
    if triangulated is None:
        raise ValueError(f"a hole's border has {len(loop)} vertices but repeats some positions")
    new_uv, triangles = triangulated
    positions = _fair(vertices, loop, ring_faces, triangles, np.vstack([domain, new_uv]))
    return Patch(triangles, positions, method, reason)


def _fair(vertices, loop, ring_faces, triangles, domain_points):
    """New vertex positions solving L^2 x = 0 with the loop and the rings around it fixed.

    L is the cotangent Laplacian, normalized to an average: on the ring faces it
    uses their 3-D angles, on the patch its 2-D domain angles (the new vertices
    have no 3-D position yet). Negative weights (two obtuse opposite angles) are
    clipped so that every row stays a weighted mean of the neighbours.
    """
    from scipy.sparse import coo_matrix, diags, identity
    from scipy.sparse.linalg import spsolve

    k = len(loop)
    n_new = len(domain_points) - k
    if n_new == 0:
        return np.empty((0, 3))
    # Local numbering: the new vertices first, then the surrounding mesh vertices.
    old = np.unique(np.concatenate([ring_faces.ravel(), loop]))
    patch_index = np.concatenate([n_new + np.searchsorted(old, loop), np.arange(n_new)])
    n = n_new + len(old)
    rows, cols, weights = [], [], []
    for local_faces, cotangent in (
        (n_new + np.searchsorted(old, ring_faces), 1.0 / np.tan(corner_angles(vertices, ring_faces))),
        (patch_index[triangles], 1.0 / np.tan(corner_angles(domain_points, triangles))),
    ):
        for c in range(3):
            # The angle at corner c weighs the opposite edge (its two other corners).
            tail, head = local_faces[:, (c + 1) % 3], local_faces[:, (c + 2) % 3]
            rows += [tail, head]
            cols += [head, tail]
            weights += [cotangent[:, c], cotangent[:, c]]
    weight = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(n, n)).tocsr()  # sums the two triangles of every edge
    weight.data = np.maximum(weight.data, MIN_COTANGENT_WEIGHT)
    laplacian = identity(n, format="csr") - diags(1.0 / np.asarray(weight.sum(axis=1)).ravel()) @ weight
    bilaplacian = (laplacian @ laplacian).tocsr()
    rhs = -(bilaplacian[:n_new, n_new:] @ vertices[old])
    return np.asarray(spsolve(bilaplacian[:n_new, :n_new].tocsc(), rhs)).reshape(n_new, 3)
