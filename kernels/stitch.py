"""``stitch``: close the gap between a cartilage and a bone surface. Method: docs/methods/stitching.md."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Mesh, Output, Param, kernel
from cartpipe.geometry.boundary import loop_lengths, unpinched_faces
from cartpipe.geometry.stitching import border_piece, closed_surface_problems, concatenate_surfaces, stitch_surfaces
from cartpipe.geometry.topology import EdgeReport

# Separate pieces dropped before stitching are warned about when they hold more than this
# share of the surface's area (below, specks that trimming cut off; the step report has them).
DROPPED_PIECES_WARNING_FRACTION = 1e-3
PAIR_FIELD = "pair"  # face field of pair_parts: which pair of parts a face belongs to


@kernel(
    "stitch",
    pops=[
        Input("cartilage", description="open cartilage surface, normals pointing away from the bone"),
        Input("bone", description="open bone surface under it, normals towards the cartilage (top)"),
    ],
    pushes=[
        Output("closed", description="closed surface: cartilage, flipped bone and the strip between"),
        Output("cartilage_area", unit="mm^2", description="area of the cartilage surface as stitched"),
        Output("bone_area", unit="mm^2", description="area of the bone surface as stitched"),
    ],
    params=[Param("verify", bool, False, description="also have manifold3d check the closed surface (slower)")],
)
def stitch(ctx, cartilage, bone, *, verify=False):
    """Join a cartilage and a bone surface into one closed surface, with a strip between their borders.

    Run ``trim_correspondence`` first. Each surface must be a disk: pieces outside its
    longest border are dropped, holes are refused; the result is closed and outward, or the
    step fails. Face field ``part``: 0 cartilage, 1 bone, 2 strip; pairs of parts
    (``pair_parts``) are stitched pair by pair (face field ``pair``). Also pushes the two
    areas as stitched. Method: docs/methods/stitching.md.
    """
    pairs = np.unique(np.r_[cartilage.face_fields[PAIR_FIELD], bone.face_fields[PAIR_FIELD]]) \
        if all(PAIR_FIELD in m.face_fields for m in (cartilage, bone)) else np.zeros(1, dtype=np.int64)
    if len(pairs) == 1:
        pieces = [(None, cartilage, bone)]
    else:
        for pair in pairs:
            empty = [f"{m.label} of pair {pair + 1}" for m in (cartilage, bone)
                     if not np.any(m.face_fields[PAIR_FIELD] == pair)]
            if empty:
                raise KernelError(f"pair {pair + 1} of {len(pairs)}: nothing is left of {' and '.join(empty)} "
                                  f"after trimming, so this pair cannot be closed and measured",
                                  hint="see the trim_correspondence report for this pair; if the part does not "
                                       "belong to the specimen, give the files without it")
        pieces = [(pair, *(m.submesh(m.face_fields[PAIR_FIELD] == pair, step=f"stitch: pair {pair + 1}")
                           .replace(label=f"{m.label} of pair {pair + 1}") for m in (cartilage, bone)))
                  for pair in pairs]
    closed, areas, reports = [], [0.0, 0.0], []
    for pair, side_1, side_2 in pieces:
        surface, (area_1, area_2), facts = _stitch_pair(ctx, side_1, side_2, verify)
        closed.append(surface)
        areas = [areas[0] + area_1, areas[1] + area_2]
        reports.append(facts if pair is None else {"pair": int(pair) + 1, **facts})  # numbered from 1, as in every report
    vertices, faces = concatenate_surfaces([(surface.vertices, surface.faces) for surface in closed])
    fields = {"part": np.concatenate([surface.part for surface in closed])}
    if len(closed) > 1:
        fields[PAIR_FIELD] = np.repeat(pairs.astype(np.int64), [len(surface.faces) for surface in closed])
        ctx.note(pairs=reports)
    else:
        ctx.note(**reports[0])
    mesh = Mesh.from_arrays(vertices, faces, label="closed", face_fields=fields,
                            history=(f"stitch({cartilage.label}, {bone.label})"
                                     + (f", {len(closed)} pairs" if len(closed) > 1 else ""),))
    volume = sum(surface.volume for surface in closed)
    # What the proof established, for `volume`: no second edge table of the closed surface. Not when
    # the proof set opposite face pairs aside: their edges count as non-manifold in an edge report.
    if all(report["opposite_face_pairs"] == 0 for report in reports):
        mesh.fact("edge_report", lambda: EdgeReport(0, 0, 0, np.zeros(3 * mesh.n_faces, dtype=bool)))
    mesh.fact("enclosed_volume", lambda: volume)
    return mesh, areas[0], areas[1]


def _stitch_pair(ctx, cartilage, bone, verify):
    """Stitch one cartilage surface and the bone under it; the closed surface, the areas of both as stitched,
    report facts."""
    cartilage_label, bone_label = cartilage.label, bone.label
    (cartilage, cartilage_loop, cartilage_facts), (bone, bone_loop, bone_facts) = (
        _single_border(ctx, cartilage), _single_border(ctx, bone))
    try:
        closed = stitch_surfaces(cartilage.vertices, cartilage.faces, cartilage_loop,
                                 bone.vertices, bone.faces, bone_loop)
    except ValueError as exc:
        raise KernelError(f"{cartilage_label} and {bone_label}: {exc}",
                          hint="stitch needs two roughly parallel open surfaces") from None
    # The pieces stitched are needed for their areas only: released before the proof, the
    # step's largest allocation (when pieces were dropped, they are copies of both surfaces).
    areas = cartilage.area, bone.area
    del cartilage, bone
    if not closed.second_flipped:
        ctx.warn(f"{cartilage_label} and {bone_label} face opposite ways: "
                 f"kept {bone_label} unflipped to close the surface")
    if closed.inverted:
        ctx.warn(f"the stitched surface had inward normals: {cartilage_label} lies under {bone_label} as their "
                 f"normals read; either the two files are swapped (then the areas of {cartilage_label} and "
                 f"{bone_label} are exchanged; volume and mean thickness are not affected) or both scans are "
                 "oriented opposite to the convention; reversed all faces")
    try:
        problems, genus, pinched, opposite = closed_surface_problems(closed, verify)
    except ImportError:
        raise KernelError("stitch `verify: true` needs manifold3d, which is not installed",
                          hint="pip install manifold3d, or leave verify off (the numpy proof always runs)") from None
    if problems:
        raise KernelError(f"stitching {cartilage_label} and {bone_label} did not give a closed, "
                          f"oriented 2-manifold: {'; '.join(problems)}",
                          hint="check that both surfaces are clean disks (largest_component, fill_holes, "
                               "trim_correspondence)")
    if genus != 0:
        ctx.warn(f"the stitched surface has genus {genus}, not 0 (a sphere-like closed surface)"
                 + (f"; {pinched} vertices where closed pieces touch" if pinched else ""))
    facts = dict(cartilage_border_vertices=len(cartilage_loop), bone_border_vertices=len(bone_loop),
                 strip_faces=int(np.count_nonzero(closed.part == 2)), genus=genus, bone_flipped=closed.second_flipped,
                 opposite_face_pairs=int(opposite))
    return closed, areas, {**facts, **{f"cartilage_{k}": v for k, v in cartilage_facts.items()},
                           **{f"bone_{k}": v for k, v in bone_facts.items()}}


def _single_border(ctx, mesh: Mesh):
    """The piece of the mesh inside its longest border, that border, and what was dropped."""
    loops = _borders(mesh)
    if not loops:
        raise KernelError(f"{mesh.label} is closed: there is no border to stitch",
                          hint="stitch joins two open surfaces (a cartilage scan and the bone surface under it): "
                               "for a closed bone give its subchondral surface under the cartilage; a closed "
                               "cartilage solid (a segmentation) is measured by solid-volume.yaml")
    facts = {"pinch_faces_dropped": 0}
    # Only the surface itself is stitched and measured: its fields (the distance step's closest
    # points, the pairing) are not copied into the pieces below.
    mesh = mesh.replace(vertex_fields={}, face_fields={})
    border_vertices = np.concatenate(loops)
    if len(np.unique(border_vertices)) < len(border_vertices):
        # A border touching itself at a vertex would make that vertex non-manifold once closed.
        unpinched = unpinched_faces(mesh.faces)
        facts["pinch_faces_dropped"] = int(np.count_nonzero(~unpinched))
        mesh = mesh.submesh(unpinched, step="stitch: faces hanging on by one border vertex dropped")
        loops = _borders(mesh)
    if len(loops) > 1:
        lengths = loop_lengths(mesh.vertices, loops)
        keep = border_piece(mesh.faces, loops, lengths, mesh.face_labels)
        facts.update(borders=len(loops), longest_border_mm=float(lengths.max()))
        if not keep.all():
            dropped, dropped_area = int(np.count_nonzero(~keep)), float(mesh.face_areas[~keep].sum())
            pieces = len(np.unique(mesh.face_labels[~keep]))
            message = (f"{mesh.label} has {len(loops)} borders: stitching the longest ({lengths.max():.1f} mm) "
                       f"and dropping {pieces} separate piece(s) of {dropped} faces ({dropped_area:.3g} mm^2)")
            (ctx.warn if dropped_area > DROPPED_PIECES_WARNING_FRACTION * mesh.area else ctx.log)(message)
            facts.update(pieces_dropped=pieces, faces_dropped=dropped, area_dropped_mm2=dropped_area)
            mesh = mesh.submesh(keep, step="stitch: piece inside the longest border")
            loops = _borders(mesh)
    if len(loops) > 1:
        raise KernelError(f"{mesh.label} has {len(loops) - 1} hole(s) inside its border: the stitched surface "
                          "would not be closed", hint="fill the holes first (fill_holes, before trim_correspondence)")
    return mesh, loops[0], facts


def _borders(mesh: Mesh) -> list:
    try:
        return mesh.boundary_loops
    except ValueError as exc:
        raise KernelError(f"{mesh.label}: {exc}", hint="repair the mesh orientation first") from None
