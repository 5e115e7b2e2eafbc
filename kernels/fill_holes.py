"""``fill_holes``: close scan holes with surface-fitted quality patches (Grabner et al. 2007, 3.2).

After Wang & Oliveira (2003): the ring of surface around a hole is fitted with a
polynomial height field over its best-fit plane, the hole's border is projected
onto that plane and triangulated by Shewchuk's Triangle as a constrained quality
mesh (largest triangle 2A, smallest angle 30 degrees, A the mean area of the
triangles on the hole's border), and the new interior vertices are lifted onto
the fitted surface. Where the projection fails (the border overlaps itself or
folds over the plane, or the surface is too steep over it), the border is
unrolled into the plane by its own edge lengths and angles instead, triangulated
there, and the new vertices are placed by bilaplacian fairing (Liepa 2003),
which always gives a manifold patch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix, diags, identity
from scipy.linalg import solve_triangular
from scipy.sparse.linalg import spsolve

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.triangulate import triangulate
from cartpipe.geometry.boundary import boundary_loops, edge_connected_face_labels, loop_lengths
from cartpipe.geometry.topology import directed_edges, edge_report
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.areas import vector_area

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

    The degree (1 to ``max_degree``) is chosen by the Bayesian information
    criterion, ``n ln(RSS / n) + p ln(n)`` for ``p`` coefficients: on a clean
    surface the residual keeps falling and the highest degree wins; on a noisy
    one it stalls at the noise level and a lower degree, which extrapolates into
    the hole more steadily, is kept.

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


def polygon_is_simple(polygon: np.ndarray) -> bool:
    """Whether a closed 2-D polygon has no crossing, touching or repeated edges.

    Parameters
    ----------
    polygon : (k, 2) float ndarray
        Vertices in order; the last connects back to the first.

    Returns
    -------
    bool

    Examples
    --------
    >>> polygon_is_simple(np.array([[0., 0], [1, 0], [1, 1], [0, 1]]))
    True
    >>> polygon_is_simple(np.array([[0., 0], [1, 1], [1, 0], [0, 1]]))
    False
    """
    k = len(polygon)
    if k < 3 or len(np.unique(polygon, axis=0)) < k:
        return False
    start, end = polygon, np.roll(polygon, -1, axis=0)
    index = np.arange(k)
    chunk = max(1, 2_000_000 // k)
    for first in range(0, k, chunk):
        i = index[first:first + chunk, None]
        j = index[None, :]
        # Adjacent edges share an endpoint by construction; every other pair must be disjoint.
        candidate = (j > i + 1) & ~((i == 0) & (j == k - 1))
        a, b = start[i], end[i]
        c, d = start[j], end[j]
        d1 = _orient(c, d, a)
        d2 = _orient(c, d, b)
        d3 = _orient(a, b, c)
        d4 = _orient(a, b, d)
        crossing = (d1 * d2 <= 0) & (d3 * d4 <= 0)
        # Collinear disjoint segments give all-zero orientations: keep only overlapping ones.
        collinear = (d1 == 0) & (d2 == 0)
        overlap = _interval_overlap(a, b, c, d)
        if np.any(candidate & crossing & (~collinear | overlap)):
            return False
    return True


def _orient(p, q, r):
    return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                   - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))


def _interval_overlap(a, b, c, d):
    low1, high1 = np.minimum(a, b), np.maximum(a, b)
    low2, high2 = np.minimum(c, d), np.maximum(c, d)
    return np.all((low1 <= high2) & (low2 <= high1), axis=-1)


def corner_angles(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Interior angle (radians) at each corner of each triangle, for 2-D or 3-D points.

    Returns
    -------
    (m, 3) float ndarray
        Column c is the angle at ``triangles[:, c]``.

    Examples
    --------
    >>> np.degrees(corner_angles(np.array([[0., 0], [1, 0], [0, 1]]), np.array([[0, 1, 2]]))).round(6)
    array([[90., 45., 45.]])
    """
    if points.shape[1] == 2:
        points = np.c_[points, np.zeros(len(points))]
    corners = points[triangles]
    angles = np.empty(triangles.shape)
    for c in range(3):
        u = corners[:, (c + 1) % 3] - corners[:, c]
        v = corners[:, (c + 2) % 3] - corners[:, c]
        angles[:, c] = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))
    return angles


def triangle_min_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Smallest interior angle of every triangle, in degrees.

    Examples
    --------
    >>> triangle_min_angles(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).round(6)
    array([45.])
    """
    return np.degrees(corner_angles(vertices, faces).min(axis=1))


@dataclass
class HoleFillResult:
    """What :func:`fill_holes` returns.

    Attributes
    ----------
    vertices : (n + p, 3) ndarray
        Input vertices followed by the new patch vertices.
    faces : (m + q, 3) ndarray
        Input faces followed by the patch faces.
    face_hole : (m + q,) int ndarray
        Index into ``holes`` of the patch each face belongs to, -1 for input faces.
    holes : list of dict
        One row per filled hole (see :func:`fill_holes`).
    open_loops : list of dict
        Boundary loops left open and why.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_hole: np.ndarray
    holes: list = field(default_factory=list)
    open_loops: list = field(default_factory=list)


@dataclass(frozen=True)
class _Patch:
    """Triangles numbered like Triangle's output: 0..k-1 the loop, k.. the new vertices."""

    triangles: np.ndarray
    new_vertices: np.ndarray
    method: str
    reason: str


def fill_holes(vertices, faces, *, keep_border=True, max_perimeter_mm=0.0, max_edges=0,
               fit_rings=4, fit_degree=4, min_angle_deg=30.0, max_area_factor=2.0) -> HoleFillResult:
    """Fill the holes of an oriented manifold surface with quality patches on a fitted surface.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Consistently oriented and edge-manifold. A loop that passes a pinch vertex
        twice stays open (a patch would make the vertex non-manifold).
    keep_border : bool
        Leave the longest boundary loop (by perimeter) of each connected component
        open: it is the outer border of the scanned surface, not a hole.
    max_perimeter_mm, max_edges : float, int
        Loops longer than this (perimeter in mm, or number of edges) stay open;
        0 means no limit.
    fit_rings : int
        Rings of vertices around the hole used to fit the local surface (>= 1).
    fit_degree : int
        Highest degree of the polynomial height field (the degree used is chosen
        per hole by the Bayesian information criterion, see :func:`fit_height_field`).
    min_angle_deg : float
        Smallest angle of the patch triangles (Grabner: 30).
    max_area_factor : float
        Largest patch triangle area, in units of A, the mean area of the triangles
        on the hole's border edges (Grabner: 2).

    Returns
    -------
    HoleFillResult
        Each ``holes`` row: ``hole`` (index), ``boundary_edges``, ``perimeter_mm``,
        ``border_triangle_area_mm2`` (A), ``added_area_mm2``, ``added_triangles``,
        ``added_vertices``, ``method`` (``plane-fit``, or the fallbacks
        ``fairing-developed`` and ``fairing-circle``),
        ``fallback_reason``, ``fit_residual_mm`` (RMS height residual of the ring
        around the hole), ``fit_degree``, ``min_angle_deg`` and ``max_area_ratio``
        (largest patch triangle / A).

    Raises
    ------
    ValueError
        If the mesh is not an oriented edge-manifold.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    >>> fill_holes(v, f).holes   # a strip has only its outer border
    []
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_vertices = len(vertices)
    seam_face_of = _seam_face_lookup(faces, n_vertices)
    loops = boundary_loops(faces)
    perimeters = [float(length) for length in loop_lengths(vertices, loops)]
    open_reasons = _open_loop_reasons(faces, n_vertices, loops, perimeters, seam_face_of, keep_border,
                                      max_perimeter_mm, max_edges)
    vertex_faces = _VertexFaces(faces, n_vertices)

    new_vertices, new_faces, face_hole, holes, open_loops = [], [], [], [], []
    n_next = n_vertices
    for loop, perimeter, reason in zip(loops, perimeters, open_reasons):
        if reason:
            open_loops.append({"boundary_edges": len(loop), "perimeter_mm": perimeter, "reason": reason})
            continue
        seam_faces = seam_face_of(loop)
        border_area = float(triangle_areas(vertices, faces[seam_faces]).mean())
        ring, ring_faces = vertex_faces.rings(loop, fit_rings)
        surface = fit_height_field(vertices[ring], vector_area(vertices, ring_faces), fit_degree)
        patch = _plane_fit_patch(vertices, faces, loop, seam_faces, surface,
                                 border_area * max_area_factor, min_angle_deg)
        if isinstance(patch, str):
            patch = _fairing_patch(vertices, loop, ring_faces, border_area * max_area_factor, min_angle_deg,
                                   reason=patch)
        k = len(loop)
        local_points = np.vstack([vertices[loop], patch.new_vertices])
        areas = triangle_areas(local_points, patch.triangles)
        holes.append({
            "hole": len(holes),
            "boundary_edges": k,
            "perimeter_mm": perimeter,
            "border_triangle_area_mm2": border_area,
            "added_area_mm2": float(areas.sum()),
            "added_triangles": len(patch.triangles),
            "added_vertices": len(patch.new_vertices),
            "method": patch.method,
            "fallback_reason": patch.reason,
            "fit_residual_mm": surface.residual,
            "fit_degree": surface.degree,
            "min_angle_deg": float(triangle_min_angles(local_points, patch.triangles).min()),
            "max_area_ratio": float(areas.max() / border_area),
        })
        global_index = np.concatenate([loop, n_next + np.arange(len(patch.new_vertices))])
        new_vertices.append(patch.new_vertices)
        new_faces.append(global_index[patch.triangles])
        face_hole.append(np.full(len(patch.triangles), len(holes) - 1))
        n_next += len(patch.new_vertices)

    return HoleFillResult(
        vertices=np.vstack([vertices, *new_vertices]),
        faces=np.vstack([faces, *new_faces]),
        face_hole=np.concatenate([np.full(len(faces), -1), *face_hole]).astype(np.int64),
        holes=holes,
        open_loops=open_loops,
    )


def _open_loop_reasons(faces, n_vertices, loops, perimeters, seam_face_of, keep_border, max_perimeter_mm,
                       max_edges):
    """Why each loop stays open ('' when it is a hole to fill); ``seam_face_of`` from :func:`_seam_face_lookup`."""
    reasons = [""] * len(loops)
    if keep_border and loops:
        # Edge-connected pieces, found through the face that walks each loop's first edge:
        # a piece hanging on by a single vertex has its own outer border, which is not a
        # hole of the piece it touches (and a pinch vertex belongs to both).
        face_label = edge_connected_face_labels(faces)
        owner = [seam_face_of(loop)[0] for loop in loops]
        longest = {}
        for i, (loop, perimeter) in enumerate(zip(loops, perimeters)):
            label = int(face_label[owner[i]])
            if label not in longest or perimeter > perimeters[longest[label]]:
                longest[label] = i
        for i in longest.values():
            reasons[i] = "outer border (longest loop of its component)"
    loop_count = np.bincount(np.concatenate([np.unique(loop) for loop in loops]), minlength=n_vertices) \
        if loops else np.zeros(n_vertices, dtype=np.int64)
    for i, (loop, perimeter) in enumerate(zip(loops, perimeters)):
        if reasons[i]:
            continue
        if len(np.unique(loop)) < len(loop):
            reasons[i] = "the loop passes a pinch vertex twice (a patch would make it non-manifold)"
        elif (loop_count[loop] > 1).any():
            reasons[i] = ("the loop touches another border at a pinch vertex (a patch could overlap "
                          "the piece hanging there)")
        elif max_perimeter_mm > 0 and perimeter > max_perimeter_mm:
            reasons[i] = f"perimeter {perimeter:.3f} mm > max_perimeter_mm"
        elif max_edges > 0 and len(loop) > max_edges:
            reasons[i] = f"{len(loop)} edges > max_edges"
    return reasons


def _seam_face_lookup(faces, n_vertices):
    """A function: ordered loop -> the face on each of its edges (loop[i] -> loop[i+1]).

    Raises ``ValueError`` unless the mesh is an oriented edge-manifold.
    """
    report = edge_report(faces)
    if report.nonmanifold_edges or report.inconsistent_edges:
        raise ValueError(f"{report.nonmanifold_edges} non-manifold edges and {report.inconsistent_edges} "
                         "edges with inconsistent winding")
    on_boundary = np.flatnonzero(report.boundary_edge)
    directed = directed_edges(faces)[on_boundary]
    keys = directed[:, 0] * np.int64(n_vertices) + directed[:, 1]
    order = np.argsort(keys)
    boundary_keys, owner = keys[order], (on_boundary % len(faces))[order]

    def lookup(loop):
        return owner[np.searchsorted(boundary_keys, loop * np.int64(n_vertices) + np.roll(loop, -1))]

    return lookup


class _VertexFaces:
    """The faces around every vertex (CSR arrays), for growing rings around a hole."""

    def __init__(self, faces, n_vertices):
        self.faces = faces
        order = np.argsort(faces.ravel(), kind="stable")
        self.face_of = order // 3
        self.start = np.concatenate([[0], np.cumsum(np.bincount(faces.ravel(), minlength=n_vertices))])

    def around(self, vertices):
        """Indices of the faces touching ``vertices`` (with repeats)."""
        starts, counts = self.start[vertices], self.start[vertices + 1] - self.start[vertices]
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        return self.face_of[offsets]

    def rings(self, seeds, rings):
        """Vertices within ``rings`` edges of ``seeds`` (sorted), and the faces among them."""
        reached = np.unique(seeds)
        frontier = reached
        for _ in range(rings):
            frontier = np.setdiff1d(self.faces[self.around(frontier)], reached)
            reached = np.union1d(reached, frontier)
        touching = self.faces[np.unique(self.around(reached))]
        return reached, touching[np.all(np.isin(touching, reached), axis=1)]


def _quality_triangulation(polygon, max_area, min_angle_deg):
    """Triangle on a polygon, adding no border vertices; -> (new 2-D points, triangles) or None."""
    k = len(polygon)
    segments = np.c_[np.arange(k), (np.arange(k) + 1) % k]
    angle = min(min_angle_deg, TRIANGLE_MAX_ANGLE_DEG)
    area = abs(_signed_area(polygon))
    # A quality mesh needs about 2 area / max_area vertices; the cap (S) guarantees
    # that Triangle stops even where the border makes the angle target unreachable.
    steiner = int(STEINER_PER_TRIANGLE * area / max_area) + k
    # 'Y': no Steiner points on the border, so the patch meets the mesh edge to edge.
    points, triangles = triangulate(polygon, segments, f"pYQq{angle:.6f}a{max_area:.12f}S{steiner}")
    if len(points) < k or not np.array_equal(points[:k], polygon):
        return None
    return points[k:], triangles


def _border_problem(polygon):
    """Why a 2-D image of a hole border cannot be triangulated ('' if it can)."""
    if not polygon_is_simple(polygon):
        return "not a simple polygon"
    # The hole lies right of the loop direction, so seen from the front the loop runs clockwise.
    if _signed_area(polygon) >= 0:
        return "runs the wrong way round"
    return ""


def _signed_area(polygon):
    """Shoelace area of a closed 2-D polygon, positive when counter-clockwise."""
    following = np.roll(polygon, -1, axis=0)
    return 0.5 * float(np.sum(polygon[:, 0] * following[:, 1] - following[:, 0] * polygon[:, 1]))


def _plane_fit_patch(vertices, faces, loop, seam_faces, surface, max_area, min_angle_deg):
    """The Wang & Oliveira patch, or a string saying why the projection cannot be used."""
    polygon = surface.to_plane(vertices[loop])[:, :2]
    problem = _border_problem(polygon)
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
    return _Patch(triangles, lifted, PLANE_FIT, "")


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


def _fairing_patch(vertices, loop, ring_faces, max_area, min_angle_deg, reason):
    """Triangulate the hole in a 2-D domain, then place new vertices by bilaplacian fairing.

    The domain is the developed border when that is a simple clockwise polygon,
    else a circle (always valid). Triangle's counter-clockwise triangles on a
    clockwise border come out with the surface's orientation.
    """
    domain, method = _developed_border(vertices, loop, ring_faces), FAIRING_DEVELOPED
    if _border_problem(domain):
        domain, method = _circle_border(vertices, loop), FAIRING_CIRCLE
    points = vertices[loop]
    fan = np.c_[np.zeros(len(loop) - 2, dtype=np.int64), np.arange(1, len(loop) - 1), np.arange(2, len(loop))]
    # The fan's vector area is that of any surface spanning the border: the domain is
    # scaled so that its triangles come out about max_area in 3-D.
    spanning_area = max(float(np.linalg.norm(vector_area(points, fan))), np.finfo(float).tiny)
    triangulated = _quality_triangulation(domain, max_area * -_signed_area(domain) / spanning_area, min_angle_deg)
    if triangulated is None:
        raise ValueError(f"a hole's border has {len(loop)} vertices but repeats some positions")
    new_uv, triangles = triangulated
    positions = _fair(vertices, loop, ring_faces, triangles, np.vstack([domain, new_uv]))
    return _Patch(triangles, positions, method, reason)


def _fair(vertices, loop, ring_faces, triangles, domain_points):
    """New vertex positions solving L^2 x = 0 with the loop and the rings around it fixed.

    L is the cotangent Laplacian, normalized to an average: on the ring faces it
    uses their 3-D angles, on the patch its 2-D domain angles (the new vertices
    have no 3-D position yet). Negative weights (two obtuse opposite angles) are
    clipped so that every row stays a weighted mean of the neighbours.
    """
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


def _extend_fields(fields, n_total):
    """Fields padded to ``n_total`` rows: NaN for float fields, zero (of the field's dtype) otherwise."""
    extended = {}
    for name, values in fields.items():
        values = np.asarray(values)
        padding = np.zeros((n_total - len(values),) + values.shape[1:], dtype=values.dtype)
        if np.issubdtype(values.dtype, np.floating):
            padding[...] = np.nan
        extended[name] = np.concatenate([values, padding])
    return extended


@kernel(
    "fill_holes",
    pops=[Input("mesh", description="open scanned surface with holes")],
    pushes=[
        Output("mesh", like="mesh", description="the surface with its holes closed"),
        Output("holes_filled", unit="count", description="holes closed"),
        Output("hole_area_added", unit="mm^2", description="total area of the patches"),
        Output("holes_fallback", unit="count", description="holes closed by the fairing fallback"),
    ],
    params=[
        Param("keep_border", bool, True,
              description="leave the longest boundary loop of each component open (the scan's outer border)"),
        Param("max_perimeter_mm", float, 0.0, unit="mm", min=0,
              description="loops with a longer perimeter stay open; 0 = no limit"),
        Param("max_edges", int, 0, unit="count", min=0,
              description="loops with more boundary edges stay open; 0 = no limit"),
        Param("fit_rings", int, 4, unit="count", min=1, max=20,
              description="rings of vertices around a hole used to fit the local surface"),
        Param("fit_degree", int, 4, min=1, max=6,
              description="highest degree of the height field fitted around a hole (chosen per hole by BIC)"),
        Param("min_angle_deg", float, 30.0, unit="deg", min=0, max=TRIANGLE_MAX_ANGLE_DEG,
              description="smallest angle of new triangles (Grabner 3.2: 30)"),
        Param("max_area_factor", float, 2.0, min=0, exclusive_min=True,
              description="largest new triangle, in mean areas A of the hole's border triangles (Grabner: 2)"),
    ],
)
def fill_holes_kernel(ctx, mesh, *, keep_border, max_perimeter_mm, max_edges, fit_rings, fit_degree,
                      min_angle_deg, max_area_factor):
    """Close the holes of a scanned surface with patches that continue the surface around them.

    Grabner et al. 2007, Section 3.2, after Wang & Oliveira 2003. For every hole:
    the vertices within ``fit_rings`` rings of its border are fitted with a
    polynomial height field over their best-fit plane (degree up to
    ``fit_degree``, chosen per hole by the Bayesian information criterion, so a
    noisy ring gets a lower degree); the
    border is projected onto the plane and triangulated by Shewchuk's Triangle
    with no angle below ``min_angle_deg`` and no triangle larger than
    ``max_area_factor`` x A (A: the mean area of the triangles on the hole's
    border edges), without adding border vertices, so the patch meets the mesh
    edge to edge; new vertices are lifted onto the fitted surface.

    Which loops are holes: every boundary loop except, with ``keep_border``, the
    longest loop (by perimeter) of each connected component, which is the outer
    border of the scan; loops over ``max_perimeter_mm`` or ``max_edges`` also stay
    open. Set ``keep_border: false`` to close a surface that should be closed.

    Fallback: where the projected border is not a simple polygon, folds over
    the plane, or the surface rises more than 45 degrees over it (a hole in a
    strongly curved region), the border is unrolled into the plane with its own
    edge lengths and corner angles (or, if that overlaps itself, put on a
    circle), triangulated there by Triangle with the same limits, and the new
    vertices are placed by bilaplacian fairing (cotangent weights) with the
    surrounding rings fixed, after Liepa 2003. That patch is manifold and
    consistently oriented by construction, but its 3-D angles and areas are not
    guaranteed; it is counted in ``holes_fallback``, warned about, and its
    method is in the report.

    The step report lists every hole (boundary edges, perimeter, added area and
    triangles, method, fit residual, smallest angle, largest area / A) and every
    loop left open. Patch faces carry the face field ``filled_hole`` (hole index,
    -1 on the input faces); existing float vertex/face fields get NaN on new
    elements.
    """
    try:
        result = fill_holes(mesh.vertices, mesh.faces, keep_border=keep_border,
                            max_perimeter_mm=max_perimeter_mm, max_edges=max_edges, fit_rings=fit_rings,
                            fit_degree=fit_degree, min_angle_deg=min_angle_deg, max_area_factor=max_area_factor)
    except ValueError as exc:
        raise KernelError(f"mesh {mesh.label!r} cannot be hole-filled: {exc}",
                          hint="run `repair` before fill_holes (it removes non-manifold faces and fixes "
                               "the winding)") from None
    fallback = [h for h in result.holes if h["method"] != PLANE_FIT]
    for hole in fallback:
        ctx.warn(f"hole {hole['hole']} ({hole['boundary_edges']} edges) closed by {hole['method']}: "
                 f"{hole['fallback_reason']}")
    added_area = float(sum(h["added_area_mm2"] for h in result.holes))
    ctx.note(holes=result.holes, open_loops=result.open_loops,
             boundary_loops_after=len(result.open_loops))
    ctx.log(f"{mesh.label}: filled {len(result.holes)} holes ({added_area:.3f} mm^2), "
            f"{len(result.open_loops)} loops left open")
    filled = mesh.replace(
        vertices=result.vertices, faces=result.faces,
        vertex_fields=_extend_fields(mesh.vertex_fields, len(result.vertices)),
        face_fields={**_extend_fields(mesh.face_fields, len(result.faces)), "filled_hole": result.face_hole},
        step=f"fill_holes ({len(result.holes)} holes)",
    )
    return filled, len(result.holes), added_area, len(fallback)
