"""Criterion (a) of correspondence trimming: faces hanging over the other surface's border (Fig. 6a)."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.trimming.corners import all_corners, any_corner
from cartpipe.geometry.trimming.pieces import reaching_border
from cartpipe.geometry.trimming.surface import closest_on, on_border


def extent_faces(side, other, candidates=None):
    """Faces of ``side`` hanging over the border of ``other`` (among ``candidates``, if given).

    Each of its three vertices is at the other surface's border: its closest point lies on
    a border edge or vertex, or the corner of its closest face nearest to it is a border
    vertex (what the paper phrases as the nearest vertex lying on the border, read from
    the closest face instead of a search over the vertices). Such a face goes when it lies
    beyond the border: all three closest points on it and sideways by more than the face's
    longest edge, or else its centroid's closest point on the border too (so the face goes
    when more than about half of it hangs over). Only pieces reaching ``side``'s border go.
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

    Examples
    --------
    A plate over half of a larger one: only the faces of the larger plate beyond the
    smaller one's border hang over it.

    >>> from scipy.spatial import Delaunay
    >>> from cartpipe.geometry.trimming.surface import TrimmedSurface
    >>> xy = np.stack(np.meshgrid(np.arange(9) * 0.5, np.arange(9) * 0.5), -1).reshape(-1, 2)
    >>> faces = Delaunay(xy).simplices
    >>> bone = np.c_[xy, np.zeros(len(xy))]
    >>> half = faces[bone[faces].mean(axis=1)[:, 0] < 2.0]
    >>> layer = TrimmedSurface.facing(bone + [0, 0, 0.5], half, bone, faces)
    >>> under = TrimmedSurface.facing(bone, faces, layer.vertices, half)
    >>> hanging = extent_faces(under, layer)
    >>> int(hanging.sum()), bool((bone[faces[hanging]].mean(axis=1)[:, 0] > 2.0).all())
    (64, True)

    References
    ----------
    Grabner G. et al. (2007), Measurement of human cartilage geometry, Section 3.5, Fig. 6a.
    """
    considered = side.face_alive if candidates is None else side.face_alive & candidates
    facts = side.facts
    # Per vertex of the faces judged (a face needs all three): whether its closest point
    # is on the other's border, or the corner of its closest face nearest to it is.
    # Only closest faces touching the border can say yes to either.
    judged = np.zeros(len(side.vertices), dtype=bool)
    judged[side.faces[considered].ravel()] = True
    judged = np.flatnonzero(judged)
    judged = judged[any_corner(other.boundary_vertex_mask()[other.faces[facts.closest_face[judged]]])]
    closest_on_border = np.zeros(len(side.vertices), dtype=bool)
    closest_on_border[judged] = on_border(other, facts.closest_point[judged], facts.closest_face[judged])
    near_border = closest_on_border.copy()
    near_border[judged] |= _nearest_corner_on_border(other, side.vertices[judged], facts.closest_face[judged])
    hanging = np.flatnonzero(considered & all_corners(near_border[side.faces]))
    mask = np.zeros(len(side.faces), dtype=bool)
    if len(hanging) == 0:
        return mask
    corners = side.faces[hanging]
    offset = side.vertices[corners] - facts.closest_point[corners]
    normal = other.own_normals[facts.closest_face[corners]]
    lateral = np.linalg.norm(offset - np.sum(offset * normal, axis=2, keepdims=True) * normal, axis=2)
    size = np.linalg.norm(side.vertices[corners] - side.vertices[np.roll(corners, 1, axis=1)], axis=2).max(axis=1)
    clear = all_corners(closest_on_border[corners] & (lateral > size[:, None]))
    mask[hanging[clear]] = True
    near = hanging[~clear]
    if len(near):
        centroid = side.vertices[side.faces[near]].mean(axis=1)
        # The corners' closest points lie on alive faces of ``other`` (the facts are fresh):
        # the nearest of them bounds the centroid's distance.
        gap = facts.closest_point[side.faces[near]] - centroid[:, None, :]
        bound = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap).min(axis=1))
        found, face = closest_on(other, centroid, bound=bound)
        mask[near] = on_border(other, found.point, face)
    return reaching_border(side, mask)


def _nearest_corner_on_border(other, points, closest_face):
    """Whether the corner of each point's closest face nearest to the point is on ``other``'s border."""
    corners = other.faces[closest_face]
    gap = other.vertices[corners] - points[:, None, :]
    nearest = np.argmin(np.einsum("ijk,ijk->ij", gap, gap), axis=1)
    return other.boundary_vertex_mask()[corners[np.arange(len(corners)), nearest]]
