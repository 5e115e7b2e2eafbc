"""``distance``: per-vertex distance from each surface to the other (Grabner et al. 2007, Section 3.4)."""

from __future__ import annotations

import time

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.layer_side import minority_side_share
from cartpipe.geometry.closest_point import TriangleMeshIndex
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.closest_point import closest_on_boundary

FIELDS = ("distance", "closest_point", "closest_face", "nearest_vertex", "closest_on_boundary")
METHODS = ("exact", "paper")
# Two surfaces are the same surface when this share of each one's vertices lies on the
# other (within COINCIDENT_RELATIVE of the mesh size): touching cartilages in contact share
# a quarter of their vertices at most (the libhip hips without gap: 27 % within 0.1 mm).
IDENTICAL_SHARE = 0.9
COINCIDENT_RELATIVE = 1e-9
# A clean layer has no vertex behind the other surface. Measured, share of the cartilage's
# area behind the bone: synthetic layers with 0.03 mm noise, flaps and overhang 0-0.1 %;
# the Lenhart knee (a model with local crossings up to 1 mm deep) 1.3 % (patella), 1.8 %
# (femur), 4.1 % (tibia on its bone patches), 5.5 % (tibia on the whole tibia); cartilage
# pushed 1.5 mm into the bone 36-49 %.
MAX_BEHIND_FRACTION = 0.1
PAIR_FIELD = "pair"






def _closest_fields(points, mesh, method):
    found = TriangleMeshIndex(mesh.vertices, mesh.faces).closest_points(points, method)
    return {
        "distance": found.distance,
        "closest_point": found.point,
        "closest_face": found.face,
        "nearest_vertex": found.nearest_vertex,
        "closest_on_boundary": closest_on_boundary(mesh.faces, mesh.n_vertices, found.face, found.barycentric),
    }


def _pairwise_closest_fields(points, point_pair, mesh, method):
    """The fields of each pair's points measured against the same pair of ``mesh`` only.

    Faces and vertices are indexed in the whole ``mesh``; every pair is a union of whole
    parts, so its border is the whole mesh's border there.
    """
    fields = {name: None for name in FIELDS}
    for pair in np.unique(point_pair):
        which = point_pair == pair
        part, vertex_index = mesh.submesh(mesh.face_fields[PAIR_FIELD] == pair, return_vertex_index=True)
        found = _closest_fields(points[which], part, method)
        found["closest_face"] = np.flatnonzero(mesh.face_fields[PAIR_FIELD] == pair)[found["closest_face"]]
        found["nearest_vertex"] = vertex_index[found["nearest_vertex"]]
        for name, values in found.items():
            if fields[name] is None:
                fields[name] = np.zeros((len(points),) + values.shape[1:], dtype=values.dtype)
            fields[name][which] = values
    return fields


def _measured_pairwise(surface, reference):
    """Whether both meshes carry ``pair_parts``' labels and hold more than one pair."""
    return (all(PAIR_FIELD in m.vertex_fields and PAIR_FIELD in m.face_fields for m in (surface, reference))
            and len(np.unique(reference.face_fields[PAIR_FIELD])) > 1)


def _distance_fields(points, mesh, method, point_pair=None):
    """The per-vertex fields for ``points`` measured against ``mesh``, plus report facts."""
    started = time.perf_counter()
    fields = (_closest_fields(points, mesh, method) if point_pair is None
              else _pairwise_closest_fields(points, point_pair, mesh, method))
    facts = {
        "to": mesh.label,
        "vertices": int(len(points)),
        "distance_max_mm": float(fields["distance"].max()),
        "distance_mean_mm": float(fields["distance"].mean()),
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
        Param("max_behind_fraction", float, MAX_BEHIND_FRACTION, min=0.0, max=0.5,
              description="largest share of the surface's area lying behind the reference (interpenetrating "
                          "surfaces) before the run stops; 0.5: no check (e.g. surfaces in contact)"),
    ],
)
def distance(ctx, surface, reference, *, method, both, max_behind_fraction=MAX_BEHIND_FRACTION):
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
    ``method: exact`` (default) returns the minimum over all triangles: a bounding volume
    hierarchy finds the face (libigl's in float64; fcpw's in float32 where it is
    installed), the distance to it is float64; with fcpw, at a near tie another face can
    be nearer by float32 rounding (measured: at most 2e-6 mm).
    ``benchmarks/bench_distance.py`` counts how often and by how much
    the paper method is wrong on the synthetic specimens (0.6 to 1.4 % of the vertices,
    by up to 0.02 mm).

    When both meshes carry the ``pair`` fields of ``pair_parts`` (several parts paired,
    e.g. two tibial plateaus over their bone patches), each vertex is measured against
    its own pair's part of the other mesh only.

    Two checks stop the run (exit 2) where the distances would give plausible-looking
    garbage downstream: the same surface given as both inputs (90 % of each one's
    vertices on the other), and interpenetrating surfaces: more than
    ``max_behind_fraction`` (10 %) of either surface's area lying on the other side of
    its partner than the rest (cartilage pushed into the bone), judged for the surface's
    vertices whose closest point is inside the reference, not on its border. The report
    gives the share behind for each direction (the reference's is noisier: bone facing a
    tissue flap lies behind it).

    Both meshes are pushed back in the order they were popped (surface, then reference).
    """
    for mesh in (surface, reference):
        if mesh.n_faces == 0:
            raise KernelError(f"mesh {mesh.label!r} has no faces: there is nothing to measure against",
                              hint="check the input file and the steps before distance")
    report = []
    pairwise = _measured_pairwise(surface, reference)

    def measure(measured, other):
        point_pair = measured.vertex_fields[PAIR_FIELD] if pairwise else None
        fields, facts = _distance_fields(measured.vertices, other, method, point_pair)
        facts["coincident_share"] = _coincident_share(fields["distance"], measured, other)
        facts["behind_share"] = _behind_share(measured, other, fields)
        report.append({"from": measured.label, **facts})
        ctx.log(f"{measured.describe()} to {other.label}: max {facts['distance_max_mm']:.3f} mm "
                f"({facts['seconds']:.2f} s)")
        return measured.with_fields(vertex=fields, step=f"distance to {other.label} ({method})")

    measured_surface = measure(surface, reference)
    measured_reference = measure(reference, surface) if both else reference
    ctx.note(method=method, pairwise=pairwise, directions=report)
    _refuse_identical(surface, reference, report)
    _refuse_interpenetrating(surface, reference, report, max_behind_fraction)
    return measured_surface, measured_reference


def _coincident_share(distances, measured, other):
    size = max(float(np.ptp(measured.vertices, axis=0).max()), float(np.ptp(other.vertices, axis=0).max()))
    return float(np.mean(distances <= COINCIDENT_RELATIVE * size))


def _behind_share(measured, other, fields):
    """Share of ``measured``'s area behind ``other`` (:func:`minority_side_share`)."""
    vertex_area = np.bincount(measured.faces.ravel(), minlength=measured.n_vertices,
                              weights=np.repeat(triangle_areas(measured.vertices, measured.faces) / 3.0, 3))
    a, b, c = (other.vertices[other.faces[fields["closest_face"], i]] for i in range(3))
    inside = ~fields["closest_on_boundary"] & (fields["distance"] > 0)
    return minority_side_share(measured.vertices, vertex_area, fields["closest_point"], np.cross(b - a, c - a),
                               inside)


def _refuse_identical(surface, reference, report):
    if all(d["coincident_share"] >= IDENTICAL_SHARE for d in report):
        shares = " and ".join(f"{100 * d['coincident_share']:.0f} % of {d['from']}'s vertices" for d in report)
        raise KernelError(f"{surface.label} and {reference.label} are the same surface: {shares} lie on the "
                          "other one, so there is no layer between them to measure",
                          hint=f"check the file given as {reference.label}: it should be the other surface "
                               f"(e.g. the bone under the cartilage), not a copy of {surface.label}")


def _refuse_interpenetrating(surface, reference, report, max_behind_fraction):
    share = report[0]["behind_share"]
    if max_behind_fraction < 0.5 and share > max_behind_fraction:
        raise KernelError(
            f"{surface.label} and {reference.label} interpenetrate: {100 * share:.0f} % of "
            f"{surface.label}'s area lies behind {reference.label} (on the other side of it than the rest, "
            f"max_behind_fraction = {100 * max_behind_fraction:g} %); a layer's two surfaces do not cross",
            hint="check the registration of the two scans (one is shifted into the other) and that the files "
                 "are this specimen's cartilage and bone; set max_behind_fraction: 0.5 on the distance step to measure anyway")
