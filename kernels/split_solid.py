"""``split_solid``: split a closed cartilage solid (MRI/CT segmentation) into its two surfaces.

The thickness, stitching and contact kernels work on two surfaces, an articular
(cartilage) surface over a subchondral (bone) surface, as a scanner delivers them
(Grabner et al. 2007, Ateshian et al. 1991). A segmentation delivers a closed solid
instead; its faces that lie on the bone, or face the bone across a small gap, are
the subchondral side, the rest is the articular side.
"""

from __future__ import annotations

import numpy as np
import trimesh

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.kernels._topology import edge_report
from cartpipe.kernels.area import triangle_areas
from cartpipe.kernels.contact import facing_faces
from cartpipe.kernels.largest_component import face_components
from cartpipe.kernels.volume import enclosed_volume


def bone_facing_faces(vertices, faces, bone_vertices, bone_faces, *, tolerance=0.1, max_gap=0.5,
                      caster=None) -> np.ndarray:
    """Which faces of a closed, outward-oriented solid lie on or face a bone surface.

    A face is bone-facing when the ray from its centroid along its outward normal,
    started ``tolerance`` behind the face (inside the solid), first crosses the bone
    within ``2 tolerance + max_gap`` on a bone face whose outward normal opposes its
    own (:func:`cartpipe.kernels.contact.facing_faces`, the same test contact areas use). That
    accepts faces lying on the bone within ``tolerance`` whatever their small tilt
    (coincident, differently triangulated surfaces), and faces separated from the
    bone by a gap of up to ``max_gap`` that look straight at it. Articular faces look
    away from the bone; the side wall at the cartilage rim looks along it and is
    articular unless the bone rises in front of it within the gap.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed solid, normals pointing out of it.
    bone_vertices : (p, 3) float ndarray
    bone_faces : (q, 3) int ndarray
        Bone surface, normals pointing out of the bone.
    tolerance : float
        How far off the bone a face may lie, in any direction.
    max_gap : float
        How far beyond that a face may be from the bone straight ahead of it.
    caster : RayCaster, optional
        Prebuilt caster for the bone.

    Returns
    -------
    (m,) bool ndarray

    Examples
    --------
    A cube standing on a bone plane z = 0 (normal +z): only its two bottom triangles face the bone.

    >>> import trimesh
    >>> cube = trimesh.creation.box(extents=(1, 1, 1)); _ = cube.apply_translation((0, 0, 0.5))
    >>> plane_v = np.array([[-5., -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]])
    >>> plane_f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> int(bone_facing_faces(cube.vertices, cube.faces, plane_v, plane_f).sum())
    2
    """
    return facing_faces(np.asarray(vertices, dtype=np.float64), faces, bone_vertices, bone_faces,
                        behind=tolerance, max_gap=tolerance + max_gap, caster=caster)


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
    report = edge_report(solid.faces)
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
    oriented = solid.replace(tm=trimesh.Trimesh(solid.vertices, faces, process=False, validate=False))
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
        tm=trimesh.Trimesh(subchondral.vertices, subchondral.faces[:, ::-1], process=False, validate=False),
        label="bone")
    areas = triangle_areas(solid.vertices, faces)
    ctx.note(
        bone_facing_faces=int(facing.sum()), articular_faces=int((~facing).sum()),
        bone_facing_area_mm2=float(areas[facing].sum()), articular_area_mm2=float(areas[~facing].sum()),
        bone_facing_components=int(np.unique(face_components(subchondral.faces, subchondral.n_vertices)).size),
        articular_components=int(np.unique(face_components(articular.faces, articular.n_vertices)).size),
    )
    return articular, subchondral
