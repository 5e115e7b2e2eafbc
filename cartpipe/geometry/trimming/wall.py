"""Criterion (c) of correspondence trimming: tissue walls standing on the other surface at the border."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.trimming.corners import all_corners
from cartpipe.geometry.trimming.pieces import pieces


def wall_faces(side, other, cos_limit: float):
    """Pieces of steep faces of ``side`` that diverge from ``other`` at the border.

    Faces steep by their own normals, within ``normal_radius`` of a face steep at that
    scale, where the normals at scale lean by at least half the wall angle; of these, the
    pieces that :func:`diverge <diverging_pieces>` go.
    Method: docs/methods/trimming.md#c-tissue-walls-fig-6b-the-part-of-a-flap-below-d0

    Parameters
    ----------
    side, other : TrimmedSurface
    cos_limit : float
        Cosine of the wall angle (0: no face is steeper, the criterion is off).

    Returns
    -------
    (m,) bool ndarray
        Faces of ``side`` to remove.

    Examples
    --------
    Parallel surfaces have no walls:

    >>> from scipy.spatial import Delaunay
    >>> from cartpipe.geometry.trimming.surface import TrimmedSurface
    >>> xy = np.stack(np.meshgrid(np.arange(9) * 0.5, np.arange(9) * 0.5), -1).reshape(-1, 2)
    >>> faces = Delaunay(xy).simplices
    >>> def facing(vertices, other):
    ...     return TrimmedSurface.facing(vertices, faces, other, faces)
    >>> bone = np.c_[xy, np.zeros(len(xy))]
    >>> layer = facing(np.c_[xy, np.full(len(xy), 1.0)], bone)
    >>> int(wall_faces(layer, facing(bone, layer.vertices), np.cos(np.radians(45))).sum())
    0

    References
    ----------
    Grabner G. et al. (2007), Measurement of human cartilage geometry, Section 3.5, Fig. 6b
    (the tissue this criterion removes; the criterion itself is cartpipe's).
    """
    from scipy.spatial import cKDTree

    own_steep = side.face_alive & all_corners(side.counterpart_cos(other, at_scale=False) < cos_limit)
    if side.normal_radius == 0 or not own_steep.any():
        return diverging_pieces(side, own_steep)
    at_scale = side.counterpart_cos(other)
    steep_at_scale = side.face_alive & all_corners(at_scale < cos_limit)
    steep = np.zeros_like(own_steep)
    # Where the normals at scale lean by less than half the wall angle, the surfaces face
    # each other at that scale: an own-steep face there is noise, even next to a wall.
    leaning = all_corners(at_scale < np.cos(0.5 * np.arccos(cos_limit)))
    if steep_at_scale.any():
        candidates = np.flatnonzero(own_steep & leaning)
        wall_vertices = side.vertices[np.unique(side.faces[steep_at_scale])]
        centroids = side.vertices[side.faces[candidates]].mean(axis=1)
        reach, _ = cKDTree(wall_vertices, balanced_tree=False).query(centroids, distance_upper_bound=side.normal_radius)
        steep[candidates[np.isfinite(reach)]] = True
    return diverging_pieces(side, steep)


def diverging_pieces(side, mask):
    """The faces of ``mask`` in pieces that touch the border and grow apart from the other surface towards it.

    Diverging: its border vertices are farther from the other surface, on average, than
    those where it meets the rest.

    Parameters
    ----------
    side : TrimmedSurface
    mask : (m,) bool ndarray

    Returns
    -------
    (m,) bool ndarray
    """
    result = np.zeros_like(mask)
    if not mask.any():
        return result
    chosen, vertices, face_piece, vertex_piece = pieces(side, mask)
    on_border = side.boundary_vertex_mask()[vertices]
    # Vertices also used by faces outside the piece: where it meets the rest.
    inner = side.vertex_use[vertices] > np.bincount(side.faces[chosen].ravel(), minlength=len(side.vertices))[vertices]
    inner &= ~on_border
    distance = side.facts.distance[vertices]
    n_pieces = int(face_piece.max()) + 1

    def mean_distance(where):
        count = np.bincount(vertex_piece[where], minlength=n_pieces)
        total = np.bincount(vertex_piece[where], weights=distance[where], minlength=n_pieces)
        return count, np.divide(total, count, out=np.zeros(n_pieces), where=count > 0)

    border_count, border_mean = mean_distance(on_border)
    inner_count, inner_mean = mean_distance(inner)
    diverging = (border_count > 0) & ((inner_count == 0) | (border_mean > inner_mean))
    result[chosen[diverging[face_piece]]] = True
    return result
