"""How far a triangle departs from the smooth surface through its corners: its chord sag."""

from __future__ import annotations

import numpy as np

#: Safety factor on the circle's chord sag ``L theta / 8`` when widening a gap range (:func:`chord_sag`).
SAG_FACTOR = 2.0
FACES_PER_BLOCK = 1 << 16


def chord_sag(vertices, faces, vertex_normals) -> np.ndarray:
    """A bound of how far each triangle departs from the smooth surface through its corners (mm).

    A chord ``L`` of a circle whose end normals differ by ``theta`` lies ``L theta / 8`` from it at
    its middle (to second order); with the triangle's longest edge and the largest angle between its
    corners' unit normals, times :data:`SAG_FACTOR`.

    Examples
    --------
    A chord of 1 mm on a circle of 10 mm (theta = 0.1): sag 0.0125 mm, bound 0.025.

    >>> v = np.array([[-0.5, 0, 0], [0.5, 0, 0], [0, 0.001, 0]])
    >>> n = np.array([[-0.05, 0, 1], [0.05, 0, 1], [0, 0, 1]]) / np.sqrt([[1.0025], [1.0025], [1]])
    >>> round(float(chord_sag(v, np.array([[0, 1, 2]]), n)[0]), 4)
    0.025
    """
    # Coordinate by coordinate on contiguous 1-D arrays (gathers from (n, 3) rows by a strided
    # column of faces are several times slower), in blocks of faces: the 18 gathered columns of
    # a whole 300k-face surface would hold 43 MB.
    columns = np.ascontiguousarray(np.asarray(faces).T)
    by_axis = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T)
    normal_axis = np.ascontiguousarray(np.asarray(vertex_normals, dtype=np.float64).T)
    sag = np.empty(columns.shape[1])
    for start in range(0, len(sag), FACES_PER_BLOCK):
        block = columns[:, start:start + FACES_PER_BLOCK]
        position = [[axis[column] for column in block] for axis in by_axis]  # [axis][corner]
        normal = [[axis[column] for column in block] for axis in normal_axis]
        longest2 = np.maximum.reduce([sum((position[a][k] - position[a][k - 1]) ** 2 for a in range(3))
                                      for k in range(3)])
        cosine = np.minimum.reduce([sum(normal[a][k] * normal[a][k - 1] for a in range(3)) for k in range(3)])
        sag[start:start + FACES_PER_BLOCK] = np.sqrt(longest2) * np.arccos(np.clip(cosine, -1.0, 1.0))
    return SAG_FACTOR / 8.0 * sag
