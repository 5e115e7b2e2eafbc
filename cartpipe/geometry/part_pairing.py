"""Pair the parts of a layer's two surfaces: each cartilage part with the bone part under it.

Method: docs/methods/components.md#pair_parts-surfaces-in-several-parts
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.topology import boundary_vertex_mask
from cartpipe.geometry.vertex_geometry import vertex_areas


#: A cartilage layer is thinner than this: farther from the bone, a part does not lie over it (mm).
MAX_GAP_MM = 10.0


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

    Examples
    --------
    >>> pairing = PartPairing(np.array([1, -1]), np.array([-1, 0]), np.array([[0.1, 0.9], [0.2, 0.1]]),
    ...                       np.array([[0.1, 0.2], [0.8, 0.1]]))
    >>> int(pairing.partner_2[pairing.partner_1[0]])
    0
    """

    partner_1: np.ndarray
    partner_2: np.ndarray
    overlap_1: np.ndarray
    overlap_2: np.ndarray


def pair_parts(vertices_1, faces_1, part_1, vertices_2, faces_2, part_2, *, min_overlap=0.5,
               one_to_one=True, max_gap=MAX_GAP_MM) -> PartPairing:
    """Pair each part of surface 1 with the part of surface 2 under it, by footprint overlap.

    Method: docs/methods/components.md#pair_parts-surfaces-in-several-parts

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
    max_gap : float
        A vertex farther than this from its nearest vertex of the other surface does not lie
        over it (a closed bone has no border, so its nearest vertex is interior to it from
        anywhere: a cartilage part 100 mm away counted as lying over it).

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
    overlap_1 = _footprint_shares(vertices_1, faces_1, part_1, k1, vertices_2, faces_2, part_2, k2, max_gap)
    overlap_2 = _footprint_shares(vertices_2, faces_2, part_2, k2, vertices_1, faces_1, part_1, k1, max_gap)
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


def _footprint_shares(vertices, faces, part, k, other_vertices, other_faces, other_part, other_k, max_gap=np.inf):
    """(k, other_k) share of each part's area whose nearest other vertex is interior to each other part
    and at most ``max_gap`` away."""
    from scipy.spatial import cKDTree

    vertices, other_vertices = np.asarray(vertices, float), np.asarray(other_vertices, float)
    vertex_area = vertex_areas(vertices, faces)
    vertex_part = np.zeros(len(vertices), dtype=np.int64)
    vertex_part[faces.ravel()] = np.repeat(part, 3)
    used = np.flatnonzero(vertex_area > 0)
    other_used = np.unique(other_faces)
    other_vertex_part = np.zeros(len(other_vertices), dtype=np.int64)
    other_vertex_part[other_faces.ravel()] = np.repeat(other_part, 3)
    interior = ~boundary_vertex_mask(other_faces, len(other_vertices))
    gap, nearest = cKDTree(other_vertices[other_used]).query(vertices[used])
    nearest = other_used[nearest]
    over = interior[nearest] & (gap <= max_gap)
    shares = np.zeros((k, other_k))
    np.add.at(shares, (vertex_part[used][over], other_vertex_part[nearest][over]), vertex_area[used][over])
    part_area = np.bincount(vertex_part[used], weights=vertex_area[used], minlength=k)
    return shares / np.maximum(part_area, np.finfo(float).tiny)[:, None]


def parts_by_decreasing_area(face_labels: np.ndarray, face_areas: np.ndarray) -> np.ndarray:
    """Renumber the parts of a surface so that part 0 is the largest by area.

    Parameters
    ----------
    face_labels : (m,) int ndarray
        Part of every face, ``0..k-1`` (e.g. edge-connected components).
    face_areas : (m,) float ndarray

    Returns
    -------
    (m,) int ndarray
        The part of every face, numbered by decreasing area (ties keep their order).

    Examples
    --------
    >>> parts_by_decreasing_area(np.array([0, 1, 1, 2]), np.array([1.0, 1.0, 1.0, 5.0])).tolist()
    [2, 1, 1, 0]
    """
    area = np.bincount(face_labels, weights=face_areas)
    rank = np.empty(len(area), dtype=np.int64)
    rank[np.argsort(-area, kind="stable")] = np.arange(len(area))
    return rank[face_labels]


def pair_numbers(partner_1: np.ndarray, k2: int, one_to_one: bool = True):
    """Number the pairs of :func:`pair_parts` by the parts of surface 1 (by decreasing area, 0, 1, ...).

    A part of surface 2 shared by several parts of surface 1 (``one_to_one`` off) takes
    the number of the first of them, and so do they all.

    Parameters
    ----------
    partner_1 : (k1,) int ndarray
        :attr:`PartPairing.partner_1`: the partner of every part of surface 1, or -1.
    k2 : int
        Number of parts of surface 2.
    one_to_one : bool
        As given to :func:`pair_parts`.

    Returns
    -------
    pair_of_1 : (k1,) int ndarray
        Pair number of every part of surface 1, -1 where unpaired.
    pair_of_2 : (k2,) int ndarray
        Pair number of every part of surface 2, -1 where unpaired.

    Examples
    --------
    >>> [p.tolist() for p in pair_numbers(np.array([1, -1, 0]), 3)]
    [[0, -1, 1], [1, 0, -1]]
    >>> [p.tolist() for p in pair_numbers(np.array([0, 0]), 1, one_to_one=False)]
    [[0, 0], [0]]
    """
    paired = np.flatnonzero(partner_1 >= 0)
    pair_of_1 = np.full(len(partner_1), -1)
    pair_of_1[paired] = np.arange(len(paired))
    pair_of_2 = np.full(k2, -1)
    for i in paired[::-1]:
        pair_of_2[partner_1[i]] = pair_of_1[i]
    if not one_to_one:
        pair_of_1[paired] = pair_of_2[partner_1[paired]]
    return pair_of_1, pair_of_2
