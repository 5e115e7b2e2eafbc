"""``split_solid``: split a closed cartilage solid (MRI/CT segmentation) into its two surfaces.

The thickness, stitching and contact kernels work on two surfaces, an articular
(cartilage) surface over a subchondral (bone) surface, as a scanner delivers them
(Grabner et al. 2007, Ateshian et al. 1991). A segmentation delivers a closed solid
instead; its faces that lie on the bone, or face the bone across a small gap, are
the subchondral side, the rest is the articular side.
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

    MRI and CT segmentations give the cartilage as a closed solid, not as the two
    surfaces a scanner gives. Rule: a face of the solid is *bone-facing* when a ray
    from its centroid along its outward normal, started ``tolerance_mm`` behind the
    face, first meets the bone within ``2 tolerance_mm + max_gap_mm``, on a bone face
    whose outward normal opposes the solid face's (so a ray that grazes the bone from
    inside, at the thin rim, does not count). So the face lies within ``tolerance_mm``
    of the bone (coincident surfaces, as in cartilage generated from CT bone) or looks
    straight at it across a gap of up to ``max_gap_mm`` (an MRI segmentation a voxel
    off the bone). All other faces, including the side wall at the rim, form the
    articular surface.

    Pushes the articular surface (label ``cartilage``, normals pointing away from the
    bone) and then the bone-facing surface as the ``bone`` (its winding reversed so
    its normals point out of the bone towards the cartilage), so ``thickness``,
    ``distance`` and ``stitch`` can follow directly. The original bone is dropped:
    the bone-facing surface is the bone exactly under the cartilage. A solid whose
    normals point inwards is re-oriented (its signed volume says so unambiguously).

    For a thickness map give the closed solid and the bone to ``thickness`` directly
    (``mri-thickness.yaml``): it casts from the bone under the footprint along the bone
    normal. ``split_solid`` followed by ``thickness`` measures along the normals of the
    solid's own bone side instead, which tilt where it rounds into the side wall, and the
    rays of its border vertices start on the articular surface (``thickness`` makes them
    NaN). Use that route only when the bone mesh is too rough for its normals but good
    enough to split the solid; the split is the way to an open articular surface for
    ``contact``, ``distance`` or ``stitch``.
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
    areas = triangle_areas(solid.vertices, faces)
    ctx.note(
        bone_facing_faces=int(facing.sum()), articular_faces=int((~facing).sum()),
        bone_facing_area_mm2=float(areas[facing].sum()), articular_area_mm2=float(areas[~facing].sum()),
        bone_facing_components=int(np.unique(face_components(subchondral.faces, subchondral.n_vertices)).size),
        articular_components=int(np.unique(face_components(articular.faces, articular.n_vertices)).size),
    )
    return articular, subchondral
