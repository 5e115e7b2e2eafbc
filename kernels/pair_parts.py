"""``pair_parts``: pair each part of a cartilage surface with the bone part under it.

Method: docs/methods/components.md; the pairing is :mod:`cartpipe.geometry.part_pairing`.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.part_pairing import MAX_GAP_MM, pair_numbers, pair_parts as pair_surface_parts, parts_by_decreasing_area
from cartpipe.kernels._support import PIECE_FIELD, describe_part

PAIR_FIELD = "pair"
# Half of a cartilage part must lie over its bone part: a plateau over its own bone patch
# lies over it all but its rim, one over the neighbouring patch lies beside it.
MIN_OVERLAP = 0.5
# Parts without a partner named one warning each; the rest in one line (all in the report).
MAX_NAMED = 3


def _one_piece(mesh):
    return PIECE_FIELD in mesh.face_fields and not np.any(mesh.face_fields[PIECE_FIELD])


@kernel(
    "pair_parts",
    pops=[
        Input("surface", description="cartilage surface, one or more parts (after drop_debris)"),
        Input("reference", description="bone surface, one or more parts (top of the stack)"),
    ],
    pushes=[
        Output("surface", like="surface", adds_fields=(PAIR_FIELD,),
               description="the paired parts, vertex and face field `pair` (0, 1, ...; reports number pairs from 1)"),
        Output("reference", like="reference", adds_fields=(PAIR_FIELD,),
               description="the paired parts, vertex and face field `pair` (0, 1, ...; reports number pairs from 1)"),
    ],
    params=[
        Param("min_overlap", float, MIN_OVERLAP, min=0.0, max=1.0, exclusive_min=True,
              description="least share of a cartilage part's area that must lie over its bone part"),
        Param("one_to_one", bool, True,
              description="each bone part takes one cartilage part (volume: each pair is stitched); false: "
                          "several cartilage parts may share one bone (thickness over a whole bone)"),
        Param("max_gap_mm", float, MAX_GAP_MM, unit="mm", min=0.0, exclusive_min=True,
              description="a part's vertices farther than this from the other surface do not lie over it"),
        Param("unpaired", str, "drop", choices=("drop", "error"),
              description="a part without a partner: drop it with a warning naming it, or stop (exit 2)"),
    ],
)
def pair_parts(ctx, surface, reference, *, min_overlap, one_to_one, unpaired, max_gap_mm=MAX_GAP_MM):
    """Pair each part of the cartilage with the bone part under it (e.g. the two tibial plateaus).

    Parts are the edge-connected pieces of each surface (run ``drop_debris`` first). Both
    surfaces come back with only their paired parts and a vertex and face field ``pair``
    (0, 1, ... by decreasing cartilage area), which ``distance``, ``stitch``, ``volume`` and
    ``thickness_stats`` measure pair by pair; a part without a partner is named in a warning
    and dropped, or stops the run (``unpaired: error``).
    Method: docs/methods/components.md#pair_parts-surfaces-in-several-parts.
    """
    # A surface drop_debris left in one piece is still one (fill_holes pads `piece` with 0).
    labels = tuple(np.zeros(m.n_faces, dtype=np.int64) if _one_piece(m)
                   else parts_by_decreasing_area(m.face_labels, m.face_areas) for m in (surface, reference))
    counts = tuple(int(lab.max()) + 1 for lab in labels)
    if counts == (1, 1):
        partner_1 = np.array([0])
        overlaps = [None]
    else:
        pairing = pair_surface_parts(surface.vertices, surface.faces, labels[0], reference.vertices,
                                     reference.faces, labels[1], min_overlap=min_overlap, one_to_one=one_to_one,
                                     max_gap=max_gap_mm)
        partner_1 = pairing.partner_1
        overlaps = [float(pairing.overlap_1[i, j]) if j >= 0 else None for i, j in enumerate(partner_1)]
    lonely = [describe_part(surface, labels[0], i) + _why_unpaired(i, pairing, partner_1, surface.label,
                                                              reference.label, min_overlap)
              for i in np.flatnonzero(partner_1 < 0)]
    lonely += [describe_part(reference, labels[1], j) + " has no part of " + surface.label + " over it"
               for j in np.flatnonzero(np.bincount(partner_1[partner_1 >= 0], minlength=counts[1]) == 0)]
    if not np.any(partner_1 >= 0):
        raise KernelError(f"no part of {surface.label} lies over a part of {reference.label} "
                          f"(at least {100 * min_overlap:g} % of its area over the part's interior): "
                          + "; ".join(lonely),
                          hint="check that the two files are the cartilage and the bone under it, in the same "
                               "frame and units")
    if lonely and unpaired == "error":
        raise KernelError("; ".join(lonely),
                          hint="give only the parts that belong together, or set unpaired: drop to measure "
                               "the paired parts only")
    for message in lonely[:MAX_NAMED]:
        ctx.warn(f"{message}: not measured")
    if len(lonely) > MAX_NAMED:
        ctx.warn(f"{len(lonely) - MAX_NAMED} more parts without a partner are not measured (the step report "
                 "names them all)")
    paired = np.flatnonzero(partner_1 >= 0)
    pair_of_1, pair_of_2 = pair_numbers(partner_1, counts[1], one_to_one)
    outputs = [_with_pairs(mesh, pair_of[lab]) for mesh, pair_of, lab in
               ((surface, pair_of_1, labels[0]), (reference, pair_of_2, labels[1]))]
    ctx.note(surface_parts=counts[0], reference_parts=counts[1],
             pairs=[{"pair": int(pair_of_1[i]) + 1, f"{surface.label}_part": int(i + 1),
                     f"{reference.label}_part": int(partner_1[i] + 1), "overlap": overlaps[i]} for i in paired],
             unpaired=lonely)
    if len(paired) > 1:
        ctx.log(f"{len(paired)} pairs of parts")
    return tuple(outputs)


def _why_unpaired(i, pairing, partner_1, surface_label, reference_label, min_overlap):
    best = int(np.argmax(pairing.overlap_1[i]))
    share = float(pairing.overlap_1[i, best])
    if share < min_overlap:
        return (f" has no part of {reference_label} under it (at most {100 * share:.0f} % of it lies over "
                f"one within max_gap_mm, min_overlap = {100 * min_overlap:g} %)")
    rival = np.flatnonzero(partner_1 == best)
    rival_text = f"{surface_label} part {int(rival[0]) + 1}" if len(rival) else "another part"
    return (f" lies over {reference_label} part {best + 1}, which is paired with {rival_text} (it covers more "
            "of it; one_to_one: each pair is measured as one layer)")


def _with_pairs(mesh, face_pair):
    keep = face_pair >= 0
    vertex_pair = np.full(mesh.n_vertices, -1, dtype=np.int64)
    vertex_pair[mesh.faces[keep].ravel()] = np.repeat(face_pair[keep], 3)
    labelled = mesh.with_fields(vertex={PAIR_FIELD: vertex_pair}, face={PAIR_FIELD: face_pair.astype(np.int64)},
                                step="pair_parts")
    return labelled if keep.all() else labelled.submesh(keep, step="pair_parts (unpaired parts dropped)")
