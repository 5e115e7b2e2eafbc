"""How far a triangle departs from the smooth surface through its corners: its chord sag."""

from __future__ import annotations

import numpy as np

#: Safety factor on the circle's chord sag ``L theta / 8`` when widening a gap range (:func:`chord_sag`).
SAG_FACTOR = 2.0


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
    corners = [np.asarray(vertices, dtype=np.float64)[faces[:, k]] for k in range(3)]
    normals = [np.asarray(vertex_normals, dtype=np.float64)[faces[:, k]] for k in range(3)]
    longest2 = np.maximum.reduce([np.einsum("ij,ij->i", corners[k] - corners[k - 1], corners[k] - corners[k - 1])
                                  for k in range(3)])
    cosine = np.minimum.reduce([np.einsum("ij,ij->i", normals[k], normals[k - 1]) for k in range(3)])
    return SAG_FACTOR * np.sqrt(longest2) * np.arccos(np.clip(cosine, -1.0, 1.0)) / 8.0
