"""Criterion (b) of correspondence trimming: borders thicker than d0, where the layer is one-sided (Fig. 6b)."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.trimming.corners import any_corner
from cartpipe.geometry.trimming.surface import closest_on

#: Criterion (b) peels a border vertex beyond d0 only where the layer, seen back from the
#: other surface, is thinner than this fraction of the vertex's distance: the surfaces
#: there diverge by more than 45 degrees at the scale of the thickness (a tissue flap),
#: while a genuine rim thicker than d0 looks as thick from both sides (cos 45 = 0.71).
RIM_TILT_COS = float(np.cos(np.radians(45.0)))


def thick_border_faces(side, d0: float, everywhere: bool = False):
    """What peeling the border vertices of ``side`` farther than ``d0`` from the other surface removes.

    Far vertices connected through far vertices to a far border vertex take their faces
    with them; unless ``everywhere``, a vertex counts as far only where the layer is also
    :func:`one_sided` there. Method: docs/methods/trimming.md#b-diverging-borders-the-d0-rule-fig-6b

    Parameters
    ----------
    side : TrimmedSurface
    d0 : float
        Maximum thickness at the border (mm).
    everywhere : bool
        The paper's rule: peel every border vertex beyond ``d0``.

    Returns
    -------
    (m,) bool ndarray
        Faces of ``side`` to remove.

    Examples
    --------
    A layer 3 mm thick up to its border: a genuine rim, kept; the paper's rule peels it all.

    >>> from scipy.spatial import Delaunay
    >>> from cartpipe.geometry.trimming.surface import TrimmedSurface
    >>> xy = np.stack(np.meshgrid(np.arange(9) * 0.5, np.arange(9) * 0.5), -1).reshape(-1, 2)
    >>> faces = Delaunay(xy).simplices
    >>> def facing(vertices, other):
    ...     return TrimmedSurface.facing(vertices, faces, other, faces)
    >>> layer = facing(np.c_[xy, np.full(len(xy), 3.0)], np.c_[xy, np.zeros(len(xy))])
    >>> int(thick_border_faces(layer, d0=2.0).sum()), int(thick_border_faces(layer, 2.0, everywhere=True).sum())
    (0, 128)

    References
    ----------
    Grabner G. et al. (2007), Measurement of human cartilage geometry, Section 3.5, Fig. 6b.
    """
    far = reaching_border_vertices(side, side.vertex_alive & (side.facts.distance > d0))
    if not everywhere and far.any():
        candidates = np.flatnonzero(far)
        far[candidates] = one_sided(side, candidates)
        far = reaching_border_vertices(side, far)
    return side.face_alive & any_corner(far[side.faces])


def one_sided(side, vertices) -> np.ndarray:
    """Whether the layer at ``vertices`` of ``side`` looks thick only from ``side`` (tissue, not cartilage).

    The test is ``back < D cos 45``: the distance back from the closest point on the other
    surface against the vertex's distance D. Method: docs/methods/trimming.md#the-d0-rule-on-real-joints

    Parameters
    ----------
    side : TrimmedSurface
    vertices : (k,) int ndarray

    Returns
    -------
    (k,) bool ndarray

    Examples
    --------
    Seen back from the bone, a parallel layer is as thick as seen from its surface:

    >>> from scipy.spatial import Delaunay
    >>> from cartpipe.geometry.trimming.surface import TrimmedSurface
    >>> xy = np.stack(np.meshgrid(np.arange(9) * 0.5, np.arange(9) * 0.5), -1).reshape(-1, 2)
    >>> faces = Delaunay(xy).simplices
    >>> def facing(vertices, other):
    ...     return TrimmedSurface.facing(vertices, faces, other, faces)
    >>> layer = facing(np.c_[xy, np.full(len(xy), 3.0)], np.c_[xy, np.zeros(len(xy))])
    >>> one_sided(layer, np.array([0, 40])).tolist()
    [False, False]
    """
    if len(vertices) == 0:
        return np.zeros(0, dtype=bool)
    # Bounded by the nearest alive vertex, not by the vertex itself: from a flap's foot the
    # surface is much nearer than the vertex, and the tighter bound searches a smaller patch.
    found, _ = closest_on(side, side.facts.closest_point[vertices])
    return found.distance < RIM_TILT_COS * side.facts.distance[vertices]


def reaching_border_vertices(side, mask) -> np.ndarray:
    """The vertices of ``mask`` connected, through edges between vertices of ``mask``, to a border vertex in it.

    Parameters
    ----------
    side : TrimmedSurface
    mask : (n,) bool ndarray

    Returns
    -------
    (n,) bool ndarray
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    seeds = mask & side.boundary_vertex_mask()
    if not seeds.any():
        return np.zeros_like(mask)
    index = np.flatnonzero(mask)
    local = np.full(len(mask), -1, dtype=np.int64)
    local[index] = np.arange(len(index))
    edges = side.edges[side.edge_use > 0]
    edges = local[edges[mask[edges[:, 0]] & mask[edges[:, 1]]]]
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])),
                       shape=(len(index), len(index)))
    _, label = connected_components(graph, directed=False)
    reached = np.zeros_like(mask)
    seeded = np.zeros(int(label.max()) + 1, dtype=bool)
    seeded[label[local[seeds]]] = True
    reached[index] = seeded[label]
    return reached
