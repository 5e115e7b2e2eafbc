"""The correspondence of a trimmed surface, re-indexed to the trimmed other surface."""

from __future__ import annotations

import numpy as np


def reindexed_correspondence(kept_vertices, facts, other_keep):
    """Per-vertex facts of the kept vertices, with face indices into the other surface as trimmed.

    A sub-mesh that keeps the faces in their order numbers them by running counts of what
    is kept. The closest faces of kept vertices are kept faces of the other surface
    (trimming refreshes them), so only those are numbered.

    Parameters
    ----------
    kept_vertices : (k,) int ndarray
        The vertices of this surface that are kept, in order.
    facts : Correspondence
        Facts of every vertex of this surface about the untrimmed other surface.
    other_keep : (m,) bool ndarray
        The faces of the other surface that are kept.

    Returns
    -------
    dict
        ``distance``, ``closest_face``, ``closest_point`` of the kept vertices.

    Examples
    --------
    >>> from cartpipe.geometry.trimming.result import Correspondence
    >>> facts = Correspondence(np.array([1.0, 2.0]), np.array([1, 1]), np.zeros((2, 3)))
    >>> fields = reindexed_correspondence(np.array([1]), facts, np.array([False, True]))
    >>> fields["distance"].tolist(), fields["closest_face"].tolist()
    ([2.0], [0])
    """
    other_face_index = np.cumsum(other_keep) - 1
    return {
        "distance": facts.distance[kept_vertices],
        "closest_face": other_face_index[facts.closest_face[kept_vertices]],
        "closest_point": facts.closest_point[kept_vertices],
    }
