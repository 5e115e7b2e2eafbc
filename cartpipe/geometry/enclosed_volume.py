"""Volume enclosed by a closed, consistently oriented triangle mesh (divergence theorem)."""

from __future__ import annotations

import numpy as np


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh, summed over tetrahedra to the mesh centre.

    The apex is the centre of the bounding box (Grabner 3.7) so the sum does not
    lose digits to a far-away origin.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed, consistently oriented; outward normals give a positive volume.

    Returns
    -------
    float

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(enclosed_volume(v, f), 12)
    0.166666666667
    """
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    a, b, c = (vertices[faces[:, i]] - centre for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


