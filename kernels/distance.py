"""``distance``: per-vertex distance from each surface to the other (Grabner et al. 2007, Section 3.4)."""

from __future__ import annotations

import time

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.kernels._closest_point import ClosestPoints, TriangleMeshIndex
from cartpipe.kernels._topology import boundary_vertex_mask, edge_report

FIELDS = ("distance", "closest_point", "closest_face", "nearest_vertex", "closest_on_boundary")
METHODS = ("exact", "paper")
# Barycentric tolerance for "the closest point lies on a boundary edge or vertex".
BOUNDARY_TOLERANCE = 1e-9


def closest_points_on_mesh(points, vertices, faces, method="exact") -> ClosestPoints:
    """Closest point on a triangle mesh to every point.

    Parameters
    ----------
    points : (n, 3) float ndarray
    vertices : (v, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face.
    method : {"exact", "paper"}
        ``"exact"``: the minimum over all triangles (fcpw's BVH, float32 face search,
        float64 distance; see :meth:`cartpipe.kernels._closest_point.TriangleMeshIndex.exact`). ``"paper"``: Grabner et
        al.'s nearest vertex, then the triangles around it; can overestimate (their Fig. 5).

    Returns
    -------
    ClosestPoints
        ``distance``, ``point``, ``face``, ``barycentric`` and ``nearest_vertex`` per point.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [4, 0, 0], [0, 4, 0]])
    >>> found = closest_points_on_mesh(np.array([[1., 1, 3]]), v, np.array([[0, 1, 2]]))
    >>> found.distance, found.point
    (array([3.]), array([[1., 1., 0.]]))
    """
    return TriangleMeshIndex(vertices, faces).closest_points(points, method)


def closest_on_boundary(faces, n_vertices, closest_face, barycentric, tolerance=BOUNDARY_TOLERANCE, edges=None):
    """Whether each closest point lies on the boundary (an open border or hole rim) of its mesh.

    A closest point is on the boundary when it is on a boundary edge of its face (the
    barycentric weight of the opposite corner is at most ``tolerance``) or at a boundary
    vertex (that corner's weight is at least ``1 - tolerance``); the vertex test catches
    points at a boundary vertex reported on a face whose own edges there are interior.

    Parameters
    ----------
    faces : (m, 3) int ndarray
        The mesh the closest points lie on.
    n_vertices : int
    closest_face : (n,) int ndarray
    barycentric : (n, 3) float ndarray
        Weights of the closest points with respect to their faces' corners.
    tolerance : float
        Relative (barycentric) tolerance.
    edges : kernels._topology.EdgeReport, optional
        The :func:`~kernels._topology.edge_report` of ``faces``, when the caller has it.

    Returns
    -------
    (n,) bool ndarray

    Examples
    --------
    >>> closest_on_boundary(np.array([[0, 1, 2]]), 3, np.array([0, 0]),
    ...                     np.array([[0.2, 0.3, 0.5], [0.5, 0.5, 0.0]]))
    array([False,  True])
    """
    faces = np.asarray(faces, dtype=np.int64)
    edges = edges or edge_report(faces)
    # directed_edges order: edges (0,1), (1,2), (2,0) of every face, i.e. opposite corners 2, 0, 1.
    edge_on_boundary = edges.boundary_edge.reshape(3, -1)[:, closest_face].T
    opposite = barycentric[:, [2, 0, 1]] <= tolerance
    corner_on_boundary = boundary_vertex_mask(faces, n_vertices, edges)[faces[closest_face]]
    at_corner = barycentric >= 1.0 - tolerance
    return (edge_on_boundary & opposite).any(axis=1) | (corner_on_boundary & at_corner).any(axis=1)


def _distance_fields(points, mesh, method):
    """The per-vertex fields for ``points`` measured against ``mesh``, plus report facts."""
    started = time.perf_counter()
    found = TriangleMeshIndex(mesh.vertices, mesh.faces).closest_points(points, method)
    fields = {
        "distance": found.distance,
        "closest_point": found.point,
        "closest_face": found.face,
        "nearest_vertex": found.nearest_vertex,
        "closest_on_boundary": closest_on_boundary(mesh.faces, mesh.n_vertices, found.face, found.barycentric),
    }
    facts = {
        "to": mesh.label,
        "vertices": int(len(points)),
        "distance_max_mm": float(found.distance.max()),
        "distance_mean_mm": float(found.distance.mean()),
        "vertices_closest_on_boundary": int(fields["closest_on_boundary"].sum()),
    }
    facts["seconds"] = round(time.perf_counter() - started, 3)
    return fields, facts


@kernel(
    "distance",
    pops=[
        Input("surface", description="mesh whose vertices are measured (e.g. cartilage)"),
        Input("reference", description="mesh measured against (e.g. bone); top of the stack"),
    ],
    pushes=[
        Output("surface", like="surface", adds_fields=FIELDS,
               description="surface with per-vertex distance fields to the reference"),
        Output("reference", like="reference", adds_fields=FIELDS, fields_when={"both": True},
               description="reference with per-vertex distance fields to the surface (when both)"),
    ],
    params=[
        Param("method", str, "exact", choices=METHODS,
              description="exact: true point-to-triangle minimum; paper: nearest vertex then its "
                          "triangles (Grabner 3.4, may overestimate)"),
        Param("both", bool, True,
              description="also measure the reference's vertices against the surface; false: only "
                          "the surface's vertices, the reference comes back unchanged"),
    ],
)
def distance(ctx, surface, reference, *, method, both):
    """Distance from every vertex of each mesh to the other mesh, as per-vertex fields.

    For every vertex of ``surface`` (and, with ``both``, of ``reference``) this finds
    the closest point on the other mesh and stores:

    - ``distance`` (mm): unsigned distance to that closest point;
    - ``closest_point`` ((n, 3), mm) and ``closest_face`` (face index in the other mesh);
    - ``nearest_vertex``: index of the nearest *vertex* of the other mesh (the paper's
      vertex-to-vertex neighbour, used to find corresponding surfaces);
    - ``closest_on_boundary``: the closest point lies on a boundary edge or vertex of the
      other mesh (barycentric tolerance 1e-9): the vertex overhangs the other mesh.

    ``method: paper`` is Grabner et al. (2007) Section 3.4: the nearest vertex, then the
    triangles and edges around it. As their Fig. 5 shows, a triangle passing close by
    with all its corners farther away is missed, so distances can be too large.
    ``method: exact`` (default) returns the minimum over all triangles: fcpw's bounding
    volume hierarchy finds the face in float32, the distance to it is float64; at a near
    tie another face can be nearer by float32 rounding (measured: at most 2e-6 mm).
    ``benchmarks/bench_distance.py`` counts how often and by how much
    the paper method is wrong on the synthetic specimens (0.6 to 1.4 % of the vertices,
    by up to 0.02 mm).

    Both meshes are pushed back in the order they were popped (surface, then reference).
    """
    for mesh in (surface, reference):
        if mesh.n_faces == 0:
            raise KernelError(f"mesh {mesh.label!r} has no faces: there is nothing to measure against",
                              hint="check the input file and the steps before distance")
    report = []

    def measure(measured, other):
        fields, facts = _distance_fields(measured.vertices, other, method)
        report.append({"from": measured.label, **facts})
        ctx.log(f"{measured.describe()} to {other.label}: max {facts['distance_max_mm']:.3f} mm "
                f"({facts['seconds']:.2f} s)")
        return measured.with_fields(vertex=fields, step=f"distance to {other.label} ({method})")

    measured_surface = measure(surface, reference)
    measured_reference = measure(reference, surface) if both else reference
    ctx.note(method=method, directions=report)
    return measured_surface, measured_reference
