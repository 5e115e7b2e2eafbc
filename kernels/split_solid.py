"""``split_solid``: split a closed cartilage solid (MRI/CT segmentation) into its two surfaces.

The thickness, stitching and contact kernels work on two surfaces, an articular
(cartilage) surface over a subchondral (bone) surface, as a scanner delivers them
(Grabner et al. 2007, Ateshian et al. 1991); a segmentation delivers a closed solid.
Method: ``docs/methods/solid-thickness.md``.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.components import face_components
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.facing import bone_facing_faces


@kernel(
    "split_solid",
    pops=[
        Input("solid", description="closed cartilage solid from a segmentation"),
        Input("bone", description="bone surface the cartilage sits on"),
    ],
    pushes=[
        Output("cartilage", description="articular surface of the solid (open), normals pointing away from the bone"),
        Output("bone", description="bone-facing surface of the solid, normals pointing to the cartilage"),
    ],
    params=[
        Param("tolerance_mm", float, 0.1, description="faces this close to the bone are bone-facing", unit="mm",
              min=0, exclusive_min=True),
        Param("max_gap_mm", float, 0.5, description="faces looking at the bone across a gap up to this are "
              "bone-facing too", unit="mm", min=0),
    ],
)
def split_solid(ctx, solid, bone, *, tolerance_mm, max_gap_mm):
    """Split a closed cartilage solid into its articular and bone-facing (subchondral) surfaces.

    A face is bone-facing when it lies within ``tolerance_mm`` of the bone or looks straight
    at it across a gap of up to ``max_gap_mm`` (the rule:
    :func:`cartpipe.geometry.facing.bone_facing_faces`); the others, the side wall at the rim
    included, form the articular surface. Pushes the articular surface (label ``cartilage``,
    normals away from the bone), then the bone-facing surface as the ``bone`` (normals towards
    the cartilage), so ``distance``, ``stitch`` or ``contact`` can follow directly; the original
    bone is dropped. A solid wound inwards is re-oriented.

    For a thickness map give the solid and the bone to ``thickness`` directly
    (``mri-thickness.yaml``): it casts along the bone's own normals. After ``split_solid`` the
    rays follow the solid's bone side, which tilts where it rounds into the side wall; use
    that route only when the bone mesh is too rough for its normals.
    """
    report = solid.edge_report
    if report.boundary_edges or report.inconsistent_edges:
        raise KernelError(
            f"mesh {solid.label!r} is not a closed, consistently oriented solid: {report.problems()}",
            hint="split_solid is for closed segmentations; an open cartilage scan is already the articular surface")
    if report.nonmanifold_edges:
        ctx.warn(f"solid {solid.label!r} has {report.nonmanifold_edges} non-manifold edges")
    faces = solid.faces
    if enclosed_volume(solid.vertices, faces) < 0:
        faces = faces[:, ::-1]
        ctx.note(solid_reoriented=True)
    oriented = solid.replace(faces=faces)
    facing = bone_facing_faces(solid.vertices, faces, bone.vertices, bone.faces,
                               tolerance=tolerance_mm, max_gap=max_gap_mm)
    if not facing.any():
        raise KernelError(f"no face of {solid.label!r} lies within {tolerance_mm:g} mm of the bone or faces it "
                          f"within {max_gap_mm:g} mm",
                          hint="check that solid and bone are in the same frame and units and that the bone's "
                               "normals point out of it, or raise max_gap_mm")
    if facing.all():
        raise KernelError(f"every face of {solid.label!r} is within the tolerance of the bone",
                          hint="lower tolerance_mm / max_gap_mm")
    articular = oriented.submesh(~facing, step="split_solid (articular surface)").replace(label="cartilage")
    subchondral = oriented.submesh(facing, step="split_solid (bone-facing surface)")
    subchondral = subchondral.replace(
        faces=subchondral.faces[:, ::-1],
        label="bone")
    areas = solid.face_areas if faces is solid.faces else triangle_areas(solid.vertices, faces)
    ctx.note(
        bone_facing_faces=int(facing.sum()), articular_faces=int((~facing).sum()),
        bone_facing_area_mm2=float(areas[facing].sum()), articular_area_mm2=float(areas[~facing].sum()),
        bone_facing_components=int(np.unique(face_components(subchondral.faces, subchondral.n_vertices)).size),
        articular_components=int(np.unique(face_components(articular.faces, articular.n_vertices)).size),
    )
    return articular, subchondral
