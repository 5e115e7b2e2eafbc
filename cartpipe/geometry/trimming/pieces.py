"""Pieces of a face selection that reach the border: no trimming criterion punches holes."""

from __future__ import annotations

import numpy as np


def pieces(side, mask):
    """The faces of ``mask``, their vertices, and the piece (vertex-connected within ``mask``) of each.

    Parameters
    ----------
    side : TrimmedSurface
    mask : (m,) bool ndarray

    Returns
    -------
    chosen : (k,) int ndarray
        The faces of ``mask``.
    vertices : (p,) int ndarray
        Their vertices, sorted.
    face_piece, vertex_piece : (k,) and (p,) int ndarrays
        Piece label of each chosen face and of each of their vertices.
    """
    from scipy.sparse import bmat, coo_matrix
    from scipy.sparse.csgraph import connected_components

    chosen = np.flatnonzero(mask)
    corners = side.faces[chosen]
    vertices, local = np.unique(corners, return_inverse=True)
    incidence = coo_matrix((np.ones(corners.size, dtype=np.int8),
                            (np.repeat(np.arange(len(chosen)), 3), local.ravel())),
                           shape=(len(chosen), len(vertices)))
    _, label = connected_components(bmat([[None, incidence], [incidence.T, None]]), directed=False)
    return chosen, vertices, label[:len(chosen)], label[len(chosen):]


def reaching_border(side, mask):
    """The faces of ``mask`` in pieces (vertex-connected within ``mask``) that touch the border.

    So that criterion (a), like (b), shrinks a surface from its border: a patch that
    qualifies in the middle (over a hole of the other surface) is left alone rather than
    punched out as a hole that nothing would close.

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
    touching = np.zeros(len(chosen) + len(vertices), dtype=bool)  # at most one piece per face or vertex
    touching[vertex_piece[on_border]] = True
    result[chosen[touching[face_piece]]] = True
    return result
