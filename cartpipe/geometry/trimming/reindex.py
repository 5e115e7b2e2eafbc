"""The correspondence of a trimmed surface, re-indexed to the trimmed other surface."""

from __future__ import annotations

import numpy as np


def reindexed_correspondence(kept_vertices, facts, other_faces, other_keep, n_other_vertices):
    """Per-vertex facts of the kept vertices, with indices into the other surface as trimmed.

    A sub-mesh that keeps the used vertices (and the faces) in their order numbers them by
    running counts of what is kept, so new indices are cumulative sums of the kept masks.

    Parameters
    ----------
    kept_vertices : (k,) int ndarray
        The vertices of this surface that are kept, in order.
    facts : Correspondence
        Facts of every vertex of this surface about the untrimmed other surface.
    other_faces : (m, 3) int ndarray
        Faces of the untrimmed other surface.
    other_keep : (m,) bool ndarray
        Its faces that are kept.
    n_other_vertices : int

    Returns
    -------
    dict
        ``distance``, ``nearest_vertex``, ``closest_face``, ``closest_point`` of the kept vertices.

    Examples
    --------
    >>> from cartpipe.geometry.trimming.result import Correspondence
    >>> facts = Correspondence(np.array([1.0, 2.0]), np.array([2, 3]), np.array([1, 1]), np.zeros((2, 3)))
    >>> fields = reindexed_correspondence(np.array([1]), facts, np.array([[0, 1, 2], [1, 2, 3]]),
    ...                                   np.array([False, True]), 4)
    >>> fields["nearest_vertex"].tolist(), fields["closest_face"].tolist()
    ([2], [0])
    """
    other_used = np.bincount(other_faces[other_keep].ravel(), minlength=n_other_vertices) > 0
    other_vertex_index = np.cumsum(other_used) - 1
    other_face_index = np.cumsum(other_keep) - 1
    return {
        "distance": facts.distance[kept_vertices],
        "nearest_vertex": other_vertex_index[facts.nearest_vertex[kept_vertices]],
        "closest_face": other_face_index[facts.closest_face[kept_vertices]],
        "closest_point": facts.closest_point[kept_vertices],
    }
