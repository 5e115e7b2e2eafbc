"""Vertex positions at a declared length scale: scanner noise removed along the normal, without shrinking.

A ray thickness starts at a bone vertex and ends on a cartilage triangle, so the noise
of both scans enters every value: at 0.02 mm noise and 0.3 mm spacing the per-vertex
error reaches ~0.07 mm (p99) and the maximum of the map is biased upwards by the
largest noise draw (+1.6 % on ``cartpipe synth layer --noise 0.02``), however well the
ray direction is estimated.

Method
------
Diffuse the positions with the same edge-graph averaging as
:func:`cartpipe.geometry.normals.vertex_normals_at_scale` (``k`` passes for ``radius``)
and keep only the displacement along the normal at scale, so a vertex moves onto the
surface at that scale and never slides along it. Plain averaging also moves a curved
surface towards its centre of curvature, by about ``k`` times one pass's variance times
the mean curvature (0.01 mm on a 20 mm sphere at 1 mm). That shift grows linearly with
``k`` while the noise is removed almost entirely after ``k`` passes, so one Richardson
step, ``2 d(k) - d(2k)``, cancels the curvature shift to first order and keeps the noise
removal: on the synthetic noisy layer the per-vertex p99 error falls from 0.062 mm to
0.018 mm and the maximum lands within 0.1 % of the truth.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.normals import _averaging_operator, passes_for_radius


def vertex_positions_at_scale(vertices, faces, radius_mm: float, normals):
    """Vertices moved along ``normals`` onto the surface at the scale ``radius_mm``.

    Inputs
    ------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    radius_mm : float
        Scale of the estimate, as in :func:`cartpipe.geometry.normals.vertex_normals_at_scale`;
        0 returns the vertices unchanged.
    normals : (n, 3) float ndarray
        Unit normals at that scale (zero rows stay where they are).

    Outputs
    -------
    (n, 3) float ndarray
        The moved vertices; the displacement of each is parallel to its normal.

    Examples
    --------
    A plane with one vertex lifted by 0.05 mm: it moves back most of the way.

    >>> x, y = np.meshgrid(np.arange(0, 6, 0.3), np.arange(0, 6, 0.3))
    >>> v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    >>> i = np.arange(x.size).reshape(x.shape)
    >>> a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    >>> f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    >>> v[i[10, 10], 2] = 0.05
    >>> moved = vertex_positions_at_scale(v, f, 1.0, np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    >>> bool(abs(moved[i[10, 10], 2]) < 0.01), bool(np.allclose(moved[:, :2], v[:, :2]))
    (True, True)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64)
    if not radius_mm > 0 or not len(faces):
        return vertices.copy()
    step, step_variance = _averaging_operator(vertices, faces, len(vertices))
    if not step_variance > 0:
        return vertices.copy()
    passes = passes_for_radius(radius_mm, step_variance)
    once = vertices
    for _ in range(passes):
        once = step @ once
    twice = once
    for _ in range(passes):
        twice = step @ twice
    shift_once = np.einsum("ij,ij->i", once - vertices, normals)
    shift_twice = np.einsum("ij,ij->i", twice - vertices, normals)
    return vertices + (2.0 * shift_once - shift_twice)[:, None] * normals
