"""Pair the parts of a layer's two surfaces: each cartilage part with the bone part under it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class PartPairing:
    """Which part of surface 2 lies under each part of surface 1.

    Attributes
    ----------
    partner_1 : (k1,) int ndarray
        For each part of surface 1, the part of surface 2 it is paired with, or -1.
    partner_2 : (k2,) int ndarray
        For each part of surface 2, its pair's part of surface 1, or -1 (unpaired;
        several parts of surface 1 can share one of surface 2 when ``one_to_one`` is off:
        then the one overlapping it most).
    overlap_1 : (k1, k2) float ndarray
        Share of the area of part i of surface 1 whose nearest vertex on surface 2 is an
        interior (non-border) vertex of part j: the footprint of i on j.
    overlap_2 : (k2, k1) float ndarray
        The same from surface 2 onto surface 1.
    """

    partner_1: np.ndarray
    partner_2: np.ndarray
    overlap_1: np.ndarray
    overlap_2: np.ndarray


def pair_parts(vertices_1, faces_1, part_1, vertices_2, faces_2, part_2, *, min_overlap=0.5,
               one_to_one=True) -> PartPairing:
    """Pair each part of surface 1 with the part of surface 2 under it, by footprint overlap.

    A vertex's footprint is its nearest vertex on the other surface; it lies *over* a
    part when that nearest vertex is an interior vertex of the part (a nearest vertex on a
    border means the vertex is beside the part, not over it: a part over nothing has its
    nearest vertices on the border of whatever is closest). The overlap of part i on part
    j is the share of i's area (vertex areas, a third of the adjacent faces' areas) over j.
    Part i of surface 1 pairs with the part j of surface 2 it overlaps most, if at least
    ``min_overlap`` of it lies over j, and, with ``one_to_one``, if i is also the part of
    surface 1 that overlaps most of j's area (surface 2 may extend past surface 1, so
    only surface 1's overlap is bounded).

    Parameters
    ----------
    vertices_1, vertices_2 : (n_i, 3) float ndarray
    faces_1, faces_2 : (m_i, 3) int ndarray
    part_1, part_2 : (m_i,) int ndarray
        Part label of every face, ``0..k_i-1`` (e.g. edge-connected components).
    min_overlap : float
        Least share of a part of surface 1 that must lie over its partner.
    one_to_one : bool
        Each part of surface 2 takes at most one part of surface 1.

    Returns
    -------
    PartPairing

    Examples
    --------
    Two squares side by side over two squares 0.1 below them, given in the other order (only
    the centre vertices are interior, a third of the area):

    >>> square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [.5, .5, 0]])
    >>> fan = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    >>> top = np.vstack([square, square + [3, 0, 0]]) + [0, 0, 0.1]
    >>> bottom = np.vstack([square + [3, 0, 0], square])
    >>> faces = np.vstack([fan, fan + 5])
    >>> parts = np.repeat([0, 1], 4)
    >>> pair_parts(top, faces, parts, bottom, faces, parts, min_overlap=0.3).partner_1.tolist()
    [1, 0]
    """
    faces_1, faces_2 = (np.asarray(f, dtype=np.int64) for f in (faces_1, faces_2))
    part_1, part_2 = (np.asarray(p, dtype=np.int64) for p in (part_1, part_2))
    k1, k2 = int(part_1.max()) + 1, int(part_2.max()) + 1
    overlap_1 = _footprint_shares(vertices_1, faces_1, part_1, k1, vertices_2, faces_2, part_2, k2)
    overlap_2 = _footprint_shares(vertices_2, faces_2, part_2, k2, vertices_1, faces_1, part_1, k1)
    best_2 = np.argmax(overlap_1, axis=1)
    best_1 = np.argmax(overlap_2, axis=1)
    paired = overlap_1[np.arange(k1), best_2] >= min_overlap
    if one_to_one:
        paired &= best_1[best_2] == np.arange(k1)
    partner_1 = np.where(paired, best_2, -1)
    partner_2 = np.full(k2, -1)
    # When parts of surface 1 share a part of surface 2, the one overlapping it most is
    # written last, so it is the one named.
    taken = np.flatnonzero(paired)
    order = taken[np.argsort(overlap_2[partner_1[taken], taken])]
    partner_2[partner_1[order]] = order
    return PartPairing(partner_1, partner_2, overlap_1, overlap_2)


def _footprint_shares(vertices, faces, part, k, other_vertices, other_faces, other_part, other_k):
    """(k, other_k) share of each part's area whose nearest other vertex is interior to each other part."""
    vertices, other_vertices = np.asarray(vertices, float), np.asarray(other_vertices, float)
    corner_area = np.repeat(_face_areas(vertices, faces) / 3.0, 3)
    vertex_area = np.bincount(faces.ravel(), weights=corner_area, minlength=len(vertices))
    vertex_part = np.zeros(len(vertices), dtype=np.int64)
    vertex_part[faces.ravel()] = np.repeat(part, 3)
    used = np.flatnonzero(vertex_area > 0)
    other_used = np.unique(other_faces)
    other_vertex_part = np.zeros(len(other_vertices), dtype=np.int64)
    other_vertex_part[other_faces.ravel()] = np.repeat(other_part, 3)
    interior = ~_border_vertex_mask(other_faces, len(other_vertices))
    _, nearest = cKDTree(other_vertices[other_used]).query(vertices[used])
    nearest = other_used[nearest]
    over = interior[nearest]
    shares = np.zeros((k, other_k))
    np.add.at(shares, (vertex_part[used][over], other_vertex_part[nearest][over]), vertex_area[used][over])
    part_area = np.bincount(vertex_part[used], weights=vertex_area[used], minlength=k)
    return shares / np.maximum(part_area, np.finfo(float).tiny)[:, None]


def _face_areas(vertices, faces):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _border_vertex_mask(faces, n_vertices):
    """Vertices on an edge used by one face only."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    mask = np.zeros(n_vertices, dtype=bool)
    mask[unique[counts == 1].ravel()] = True
    return mask
