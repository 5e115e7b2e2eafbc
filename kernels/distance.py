"""``distance``: per-vertex distance from each surface to the other (Grabner et al. 2007, Section 3.4)."""

from __future__ import annotations

import time

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.distance_fields import (
    FIELDS,
    IDENTICAL_SHARE,
    MAX_BEHIND_FRACTION,
    METHODS,
    behind_share,
    closest_fields,
    coincident_share,
)

PAIR_FIELD = "pair"
# Both surfaces with at least this share of their border vertices on the other: two halves of one
# solid (a patched hole's border on one side no longer lies on the other: the split hips give 92 %).
HALVES_SHARE = 0.5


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

    Adds ``distance`` (mm), ``closest_point``, ``closest_face`` and ``closest_on_boundary``
    to ``surface`` (and, with ``both``, to ``reference``), exact by
    default or by the paper's nearest-vertex method. Meshes paired by ``pair_parts`` are
    measured pair by pair. The run stops (exit 2) when the two inputs are the same surface,
    or when more than ``max_behind_fraction`` of the surface's area lies behind the
    reference (interpenetrating scans). Both meshes are pushed back in the order they were
    popped. Method: docs/methods/distance.md.
    """
    for mesh in (surface, reference):
        if mesh.n_faces == 0:
            raise KernelError(f"mesh {mesh.label!r} has no faces: there is nothing to measure against",
                              hint="check the input file and the steps before distance")
    for mesh in (surface, reference):
        # Computed before the fields are added, so that both outputs carry it (to trimming).
        mesh.face_normal_vectors
    report = []
    pairwise = (all(PAIR_FIELD in m.vertex_fields and PAIR_FIELD in m.face_fields for m in (surface, reference))
                and len(np.unique(reference.face_fields[PAIR_FIELD])) > 1)

    # The larger extent of the two, for coincident_share in both directions.
    size = max(float(np.ptp(mesh.vertices, axis=0).max()) for mesh in (surface, reference))

    def measure(measured, other):
        started = time.perf_counter()
        fields = closest_fields(measured.vertices, other.vertices, other.faces, method,
                                face_pair=other.face_fields[PAIR_FIELD] if pairwise else None,
                                point_pair=measured.vertex_fields[PAIR_FIELD] if pairwise else None,
                                edges=None if pairwise else other.edge_report,
                                boundary_vertices=None if pairwise else other.boundary_vertex_mask)
        facts = {"to": other.label, "vertices": measured.n_vertices,
                 "distance_max_mm": float(fields["distance"].max()),
                 "distance_mean_mm": float(fields["distance"].mean()),
                 "vertices_closest_on_boundary": int(fields["closest_on_boundary"].sum()),
                 "seconds": round(time.perf_counter() - started, 3),
                 "coincident_share": coincident_share(fields["distance"], measured.vertices, other.vertices,
                                                     size=size),
                 "behind_share": behind_share(measured.vertices, measured.faces, other.vertices, other.faces, fields,
                                              face_areas=measured.face_areas,
                                              other_face_normals=other.face_normal_vectors)}
        report.append({"from": measured.label, **facts})
        ctx.log(f"{measured.describe()} to {other.label}: max {facts['distance_max_mm']:.3f} mm "
                f"({facts['seconds']:.2f} s)")
        return measured.with_fields(vertex=fields, step=f"distance to {other.label} ({method})")

    measured_surface = measure(surface, reference)
    measured_reference = measure(reference, surface) if both else reference
    ctx.note(method=method, pairwise=pairwise, directions=report)
    if all(d["coincident_share"] >= IDENTICAL_SHARE for d in report):
        shares = " and ".join(f"{100 * d['coincident_share']:.0f} % of {d['from']}'s vertices" for d in report)
        raise KernelError(f"{surface.label} and {reference.label} are the same surface: {shares} lie on the "
                          "other one, so there is no layer between them to measure",
                          hint=f"check the file given as {reference.label}: it should be the other surface "
                               f"(e.g. the bone under the cartilage), not a copy of {surface.label}")
    if both:
        _refuse_halves_of_one_solid(measured_surface, measured_reference, size)
    share = report[0]["behind_share"]
    if max_behind_fraction < 0.5 and share > max_behind_fraction:
        if surface.edge_report.closed:
            # A segmentation's cartilage solid lies on the bone with half its surface: it is no scan.
            raise KernelError(
                f"{surface.label} is a closed solid (an MRI/CT segmentation), not a scanned surface: "
                f"{100 * share:.0f} % of its area lies behind {reference.label}",
                hint="measure a closed cartilage solid with solid-volume.yaml (volume, area) or "
                     "mri-thickness.yaml (thickness along the bone normal)")
        raise KernelError(
            f"{surface.label} and {reference.label} interpenetrate: {100 * share:.0f} % of "
            f"{surface.label}'s area lies behind {reference.label} (on the other side of it than the rest, "
            f"max_behind_fraction = {100 * max_behind_fraction:g} %); a layer's two surfaces do not cross",
            hint="check the registration of the two scans (one is shifted into the other) and that the files "
                 "are this specimen's cartilage and bone; set max_behind_fraction: 0.5 on the distance step to "
                 "measure anyway")
    return measured_surface, measured_reference


def _refuse_halves_of_one_solid(surface, reference, size):
    """Two surfaces whose borders lie on each other all along are the two sides of one closed solid.

    A segmentation's solid split in two (its articular side and its bone side) meets itself at
    its rim: every border vertex of each lies exactly on the other, where no scan's does (the
    real joints and the synthetic scans: none of their border vertices within 1e-9 of the other
    surface's size). Trimming and stitching would patch and close the two sides again, each in
    its own way: the split libhip m3 hip read 1.3-3.5 % below the solid's own volume, or stopped
    at stitch with a hole blamed on fill_holes.
    """
    shares = []
    for mesh in (surface, reference):
        border = mesh.boundary_vertex_mask
        if not border.any():
            return
        shares.append(coincident_share(mesh.vertex_fields["distance"][border], mesh.vertices[border],
                                       mesh.vertices, size=size))
    if min(shares) >= HALVES_SHARE:
        raise KernelError(
            f"{surface.label} and {reference.label} meet along the whole of their borders "
            f"({100 * shares[0]:.0f} % and {100 * shares[1]:.0f} % of their border vertices lie on the other): they "
            "are the two sides of one closed solid (a segmentation split in two), not a scanned layer",
            hint="measure the closed solid itself with solid-volume.yaml (volume, area) or mri-thickness.yaml "
                 "(thickness map); with only the two halves, join them into one file first")
