"""Criterion (a) of correspondence trimming: faces hanging over the other surface's border (Fig. 6a)."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.trimming.corners import all_corners
from cartpipe.geometry.trimming.pieces import reaching_border
from cartpipe.geometry.trimming.surface import closest_on, on_border


def extent_faces(side, other, candidates=None):
    """Faces of ``side`` hanging over the border of ``other`` (among ``candidates``, if given).

    All three vertices have their nearest neighbour on the other surface's border, and
    the face lies beyond it (centroid test); only pieces reaching ``side``'s border go.
    Method: docs/methods/trimming.md#a-different-extents-fig-6a

    Parameters
    ----------
    side, other : TrimmedSurface
    candidates : (m,) bool ndarray, optional
        Only these faces of ``side`` are judged.

    Returns
    -------
    (m,) bool ndarray
        Faces of ``side`` to remove.

    References
    ----------
    Grabner G. et al. (2007), Measurement of human cartilage geometry, Section 3.5, Fig. 6a.
    """
    border = other.boundary_vertex_mask()
    considered = side.face_alive if candidates is None else side.face_alive & candidates
    hanging = np.flatnonzero(considered & all_corners(border[side.facts.nearest_vertex[side.faces]]))
    mask = np.zeros(len(side.faces), dtype=bool)
    if len(hanging) == 0:
        return mask
    corners = side.faces[hanging]
    facts = side.facts
    offset = side.vertices[corners] - facts.closest_point[corners]
    normal = other.own_normals[facts.closest_face[corners]]
    lateral = np.linalg.norm(offset - np.sum(offset * normal, axis=2, keepdims=True) * normal, axis=2)
    size = np.linalg.norm(side.vertices[corners] - side.vertices[np.roll(corners, 1, axis=1)], axis=2).max(axis=1)
    corner_on_border = on_border(other, facts.closest_point[corners.ravel()], facts.closest_face[corners.ravel()])
    clear = all_corners(corner_on_border.reshape(-1, 3) & (lateral > size[:, None]))
    mask[hanging[clear]] = True
    near = hanging[~clear]
    if len(near):
        found, face, _ = closest_on(other, side.vertices[side.faces[near]].mean(axis=1))
        mask[near] = on_border(other, found.point, face)
    return reaching_border(side, mask)
