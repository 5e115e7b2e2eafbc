"""Correspondence trimming: the rounds of criteria (a), (b) and (c) over two facing surfaces."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.boundary import unpinched_faces
from cartpipe.geometry.trimming.corners import all_corners, any_corner
from cartpipe.geometry.trimming.d0 import thick_border_faces
from cartpipe.geometry.trimming.extent import extent_faces
from cartpipe.geometry.trimming.result import EXTENT, PINCH, THICK, WALL, Correspondence, SurfacesVanished, TrimResult
from cartpipe.geometry.trimming.surface import TrimmedSurface, on_border, refresh
from cartpipe.geometry.trimming.wall import wall_faces

#: Criterion (c): a layer's surface tilted by more than this from the other one thickens
#: (or thins) by more than 1 mm per mm; the tissue flaps of Fig. 6b stand at ~80-90 degrees.
WALL_ANGLE_DEG = 45.0
#: Criterion (c) locates walls with normals averaged over this radius (mm), so that scanner
#: noise (0.03 mm at 0.1-0.3 mm spacing tilts one-ring normals by up to ~50 degrees) finds none.
NORMAL_RADIUS_MM = 1.0
PAIRS = ((0, 1), (1, 0))


def trim_correspondence(vertices_1, faces_1, correspondence_1: Correspondence,
                        vertices_2, faces_2, correspondence_2: Correspondence,
                        d0: float = 2.0, wall_angle_deg: float = WALL_ANGLE_DEG,
                        normal_radius: float = NORMAL_RADIUS_MM, d0_everywhere: bool = False,
                        edge_tables=(None, None), face_normal_vectors=(None, None)) -> TrimResult:
    """Remove the non-corresponding parts of two facing surfaces (Grabner et al. 2007, 3.5).

    Criteria (a) extent (:func:`~cartpipe.geometry.trimming.extent.extent_faces`), (b) d0
    (:func:`~cartpipe.geometry.trimming.d0.thick_border_faces`) and (c) wall
    (:func:`~cartpipe.geometry.trimming.wall.wall_faces`) remove border pieces of both
    surfaces, never holes; the correspondence of what is left is kept exact.

    Method: docs/methods/trimming.md

    Parameters
    ----------
    vertices_1, vertices_2 : (n_i, 3) float ndarray
    faces_1, faces_2 : (m_i, 3) int ndarray
    correspondence_1, correspondence_2 : Correspondence
        For each vertex of one surface, the facts about the other (``distance`` kernel).
    d0 : float
        Maximum thickness at the border, in the units of the vertices (mm).
    wall_angle_deg : float
        Criterion (c): faces steeper than this to the other surface are wall (90 turns
        the criterion off).
    normal_radius : float
        Criterion (c) judges face normals at this scale (mm; 0: each face's own normal),
        see :func:`cartpipe.geometry.normals.face_normals_at_scale`.
    d0_everywhere : bool
        Criterion (b) as in the paper: every border vertex beyond ``d0`` is peeled, also
        where the layer is genuinely that thick.
    edge_tables : pair of (edge_of, edges) or None
        :func:`cartpipe.geometry.topology.edge_table` of each surface's faces, when the
        caller has them (``Mesh.edge_table``).
    face_normal_vectors : pair of (m_i, 3) float ndarrays or None
        :func:`cartpipe.geometry.areas.triangle_normals` of each surface, when the caller
        has them (``Mesh.face_normal_vectors``).

    Returns
    -------
    TrimResult

    Raises
    ------
    SurfacesVanished
        When a surface loses all its faces: by (a), the surfaces do not overlap;
        by (b), no closed ring within ``d0`` exists and d0 is too small for the specimen;
        by (c), the surfaces stand across each other instead of facing each other.

    Examples
    --------
    Two parallel 0.1 mm grids 0.3 mm apart; the second is 1.5 mm long, the first 1 mm:

    >>> from cartpipe.geometry.closest_point import closest_points_on_mesh
    >>> from cartpipe.geometry.trimming import EXTENT, THICK
    >>> def plate(columns, z):
    ...     x, y = np.meshgrid(np.arange(columns + 1) * 0.1, np.arange(11) * 0.1, indexing="ij")
    ...     v = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    ...     a = (np.arange(columns)[:, None] * 11 + np.arange(10)).ravel()
    ...     return v, np.r_[np.c_[a, a + 11, a + 12], np.c_[a, a + 12, a + 1]]
    >>> (v1, f1), (v2, f2) = plate(10, 0.3), plate(15, 0.0)
    >>> def facts(found):
    ...     return Correspondence(found.distance, found.face, found.point)
    >>> result = trim_correspondence(v1, f1, facts(closest_points_on_mesh(v1, v2, f2)),
    ...                              v2, f2, facts(closest_points_on_mesh(v2, v1, f1)))
    >>> result.removed(EXTENT), result.removed(THICK)
    ((0, 100), (0, 0))

    Exactly the 100 faces of the overhang go.

    References
    ----------
    Grabner G., Trobin W., Rüther M., Bischof H., Wozelka R. et al. (2007), Measurement of
    human cartilage geometry, Section 3.5 "Find corresponding surfaces" and Fig. 6.
    """
    surfaces = (TrimmedSurface(vertices_1, faces_1, correspondence_1, normal_radius, edge_tables[0],
                               face_normal_vectors[0]),
                TrimmedSurface(vertices_2, faces_2, correspondence_2, normal_radius, edge_tables[1],
                               face_normal_vectors[1]))
    recomputed = [0, 0]

    def remove(s, mask, criterion):
        count = surfaces[s].remove(mask, criterion)
        if surfaces[s].n_faces_alive == 0:
            raise SurfacesVanished(criterion, s, d0, wall_angle_deg)
        return count

    def remove_both(masks, criterion):
        # Both masks were judged from the same state before either surface changes.
        return sum(remove(s, masks[s], criterion) for s in (0, 1))

    remove_both([extent_faces(surfaces[s], surfaces[o]) for s, o in PAIRS], EXTENT)
    for s, o in PAIRS:
        recomputed[s] += len(refresh(surfaces[s], surfaces[o]))
    # At 90 degrees nothing is steeper: (c) is off.
    cos_limit = np.cos(np.radians(wall_angle_deg)) if wall_angle_deg < 90.0 else 0.0
    passes = 0
    while True:
        passes += 1
        border_before = [side.boundary_vertex_mask().copy() for side in surfaces]
        uncovered = [np.zeros(len(side.vertices), dtype=bool) for side in surfaces]

        def refresh_uncovering(s, o):
            stale = refresh(surfaces[s], surfaces[o])
            recomputed[s] += len(stale)
            uncovered[s][stale] = True

        removed = 0
        for s, o in PAIRS:
            refresh_uncovering(s, o)
            removed += remove(s, thick_border_faces(surfaces[s], d0, d0_everywhere), THICK)
        for s, o in PAIRS:
            refresh_uncovering(s, o)
        removed += remove_both([wall_faces(surfaces[s], surfaces[o], cos_limit) for s, o in PAIRS], WALL)
        if not removed:
            break
        for s, o in PAIRS:
            refresh_uncovering(s, o)
        # d0 and the walls can uncover an overhang that a thick rim hid from (a) (the
        # bone under a flap has its closest points on the flap): re-judge (a), but only
        # for faces facing a border they have just moved (their counterpart was trimmed
        # away, or their closest face touches a vertex that became border), so borders
        # that already matched are not eroded again.
        facing = []
        for s, o in PAIRS:
            moved_border = surfaces[o].boundary_vertex_mask() & ~border_before[o]
            touches_moved = any_corner(moved_border[surfaces[o].faces[surfaces[s].facts.closest_face]])
            facing.append(all_corners((uncovered[s] | touches_moved)[surfaces[s].faces]))
        remove_both([extent_faces(surfaces[s], surfaces[o], facing[s]) for s, o in PAIRS], EXTENT)
        # What (a) has just moved is caught up on, not counted as uncovered: (a) must not
        # feed on itself.
        for s, o in PAIRS:
            recomputed[s] += len(refresh(surfaces[s], surfaces[o]))
    # Trimming can leave a few faces hanging on by one border vertex; the stitched
    # surface would be pinched there, so they go too.
    for surface in surfaces:
        surface.remove(~unpinched_faces(surface.faces, surface.face_alive, surface.edge_of), PINCH)
    for s, o in PAIRS:
        recomputed[s] += len(refresh(surfaces[s], surfaces[o]))
    return TrimResult(
        removed_by=tuple(s.removed_by for s in surfaces),
        footprint=tuple(_footprint(surfaces[s], surfaces[o]) for s, o in PAIRS),
        correspondence=tuple(s.facts for s in surfaces),
        passes=passes,
        recomputed=tuple(recomputed),
        closest_on_border=tuple(on_border(surfaces[o], surfaces[s].facts.closest_point, surfaces[s].facts.closest_face)
                                for s, o in PAIRS),
    )


def _footprint(side, other) -> np.ndarray:
    """(m,) area of each face of ``side`` projected onto ``other`` (see ``TrimResult.footprint``)."""
    cos = side.counterpart_cos(other, at_scale=False)
    return side.face_areas * ((cos[:, 0] + cos[:, 1] + cos[:, 2]) / 3.0)
