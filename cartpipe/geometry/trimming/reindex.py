"""The correspondence of a trimmed surface, re-indexed to the trimmed other surface."""

from __future__ import annotations

import numpy as np


def reindexed_correspondence(kept_vertices, facts, other_kept_vertices, other_keep, n_other_vertices):
    """Per-vertex facts of the kept vertices, with indices into the other surface as trimmed.

    A sub-mesh that keeps the used vertices (and the faces) in their order numbers them by
    running counts of what is kept. The facts of kept vertices refer to kept vertices and
    faces of the other surface (trimming refreshes them), so only those are numbered.

    Parameters
    ----------
    kept_vertices : (k,) int ndarray
        The vertices of this surface that are kept, in order.
    facts : Correspondence
        Facts of every vertex of this surface about the untrimmed other surface.
    other_kept_vertices : (p,) int ndarray
        The vertices of the other surface that are kept, in order.
    other_keep : (m,) bool ndarray
        The faces of the other surface that are kept.
    n_other_vertices : int

    Returns
    -------
    dict
        ``distance``, ``nearest_vertex``, ``closest_face``, ``closest_point`` of the kept vertices.

    Examples
    --------
    >>> from cartpipe.geometry.trimming.result import Correspondence
    >>> facts = Correspondence(np.array([1.0, 2.0]), np.array([2, 3]), np.array([1, 1]), np.zeros((2, 3)))
    >>> fields = reindexed_correspondence(np.array([1]), facts, np.array([1, 2, 3]), np.array([False, True]), 4)
    >>> fields["nearest_vertex"].tolist(), fields["closest_face"].tolist()
    ([2], [0])
    """
    other_vertex_index = np.full(n_other_vertices, -1, dtype=np.int64)
    other_vertex_index[other_kept_vertices] = np.arange(len(other_kept_vertices))
    other_face_index = np.cumsum(other_keep) - 1
    return {
        "distance": facts.distance[kept_vertices],
        "nearest_vertex": other_vertex_index[facts.nearest_vertex[kept_vertices]],
        "closest_face": other_face_index[facts.closest_face[kept_vertices]],
        "closest_point": facts.closest_point[kept_vertices],
    }
