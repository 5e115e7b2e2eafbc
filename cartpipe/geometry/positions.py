"""Normals and vertex positions at a declared length scale: scanner noise removed from both, without shrinking.

A ray thickness starts at a bone vertex and ends on a cartilage triangle, so the noise
of both scans enters every value: at 0.02 mm noise and 0.3 mm spacing the per-vertex
error reaches ~0.07 mm (p99) and the maximum of the map is biased upwards by the
largest noise draw (+1.3 % on ``cartpipe synth layer --noise 0.02``), however well the
ray direction is estimated.

Method
------
The normals are those of :func:`cartpipe.geometry.normals.vertex_normals_at_scale`
(``k`` diffusion passes over the edge graph for ``radius``). The positions ride along in
the same passes: each vertex keeps only the displacement of its diffused position along
its normal at scale, so it moves onto the surface at that scale and never slides along it.
Plain averaging also moves a curved surface towards its centre of curvature, by about the
passes times one pass's variance times the mean curvature (0.01 mm on a 20 mm sphere at
1 mm). That shift grows linearly with the passes while the noise is mostly gone after
half of them, so one Richardson step, ``2 d(h) - d(2h)`` with ``h = ceil(k/2)``, cancels the curvature shift to
first order and keeps the noise removal. On the synthetic noisy layer (0.02 mm, 0.32 mm
spacing, 1 mm) the per-vertex p99 error falls from 0.070 mm to 0.024 mm and the maximum
lands within 0.2 % of the truth; on the clean layer the values move by under 0.006 mm.
No extra passes are needed: the positions are three more columns of the normals' passes.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.normals import AveragingOperator, _area_weighted_sums, _unit, averaging_operator, passes_for_radius


def surface_at_scale(vertices, faces, radius_mm: float, *, operator: AveragingOperator | None = None,
                     raw_normals=None):
    """Unit vertex normals and vertex positions of the surface at the scale ``radius_mm``.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Consistently wound; the normals follow the winding.
    radius_mm : float
        Scale of the estimate, as in :func:`cartpipe.geometry.normals.vertex_normals_at_scale`;
        0 returns the raw area-weighted normals and the vertices unchanged.
    operator : AveragingOperator, optional
        :func:`cartpipe.geometry.normals.averaging_operator` of the mesh, when the caller keeps one.
    raw_normals : (n, 3) float ndarray, optional
        ``vertex_normals_at_scale(vertices, faces, 0.0)``, when the caller has them.

    Returns
    -------
    normals : (n, 3) float ndarray
        Equal to ``vertex_normals_at_scale(vertices, faces, radius_mm)``.
    positions : (n, 3) float ndarray
        The vertices moved along their normals onto the surface at that scale.

    Examples
    --------
    A plane with one vertex lifted by 0.05 mm: it moves back most of the way, and only along z.

    >>> x, y = np.meshgrid(np.arange(0, 6, 0.3), np.arange(0, 6, 0.3))
    >>> v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    >>> i = np.arange(x.size).reshape(x.shape)
    >>> a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    >>> f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    >>> v[i[10, 10], 2] = 0.05
    >>> normals, moved = surface_at_scale(v, f, 1.0)
    >>> bool(abs(moved[i[10, 10], 2]) < 0.02), bool(np.allclose(moved[:, :2], v[:, :2]))
    (True, True)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    field = _unit(_area_weighted_sums(vertices, faces)) if raw_normals is None else raw_normals
    passes = 0
    if radius_mm > 0 and len(faces):
        operator = operator or averaging_operator(vertices, faces)
        if operator.step_variance > 0:
            passes = passes_for_radius(radius_mm, operator.step_variance)
    if passes == 0:
        return field, vertices.copy()
    # The passes run in float32 (half the memory traffic of each sparse product) on positions
    # relative to their centre, so rounding is ~1e-7 of the mesh size (a few nanometres on a
    # joint), not of far-away scanner coordinates; the displacements are applied in float64.
    centre = vertices.mean(axis=0)
    step = operator.step_float32
    stacked = np.hstack([field, vertices - centre]).astype(np.float32)
    # Richardson needs two different pass counts: half and twice that (one extra pass when the
    # count is odd or 1; the normals are taken after exactly ``passes``).
    half = (passes + 1) // 2
    for done in range(1, 2 * half + 1):
        stacked = step @ stacked if done <= passes else np.hstack([stacked[:, :3], step @ stacked[:, 3:]])
        if done == half:
            at_half = stacked[:, 3:].astype(np.float64) + centre
        if done == passes:
            normals = _unit(stacked[:, :3].astype(np.float64))
    shift_half = np.einsum("ij,ij->i", at_half - vertices, normals)
    shift_full = np.einsum("ij,ij->i", stacked[:, 3:].astype(np.float64) + centre - vertices, normals)
    return normals, vertices + (2.0 * shift_half - shift_full)[:, None] * normals
