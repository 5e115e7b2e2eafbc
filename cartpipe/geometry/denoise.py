"""Bilateral mesh denoising (Fleishman, Drori & Cohen-Or 2003), as Grabner et al. 2007, 3.3 and 5.2.

Method: docs/methods/denoise.md

References
----------
Fleishman, S., Drori, I., Cohen-Or, D. (2003). Bilateral mesh denoising. ACM SIGGRAPH, 950-953.
Grabner, M., et al. (2007). Measurement of human cartilage geometry, Sections 3.3 and 5.2
(/work/shared/papers/grabner-2007-measurement-of-human-cartilage-geometry.txt).
Desbrun, M., Meyer, M., Schroeder, P., Barr, A. (1999). Implicit fairing of irregular meshes
using diffusion and curvature flow. ACM SIGGRAPH, 317-324 (volume preservation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_areas, triangle_normals
from cartpipe.geometry.enclosed_volume import enclosed_volume

#: Grabner et al. 2007, Section 5.2: sigma_s = 0.03 mm (sigma_c = the mean vertex distance, 0.18 mm there).
PAPER_SIGMA_S_MM = 0.03


def neighbour_pairs(vertices: np.ndarray, radius: float) -> np.ndarray:
    """(p, 2) int ndarray of vertex pairs ``i < j`` closer than ``radius`` (a k-d tree ball query).

    Examples
    --------
    >>> neighbour_pairs(np.array([[0., 0, 0], [1, 0, 0], [5, 0, 0]]), 2.0).tolist()
    [[0, 1]]
    """
    from scipy.spatial import cKDTree

    return cKDTree(vertices).query_pairs(radius, output_type="ndarray")


def bilateral_denoise(vertices, faces, *, sigma_c, sigma_s, iterations, fixed=None, pairs=None,
                      preserve_volume=True):
    """Fleishman, Drori & Cohen-Or (2003) bilateral denoising, all vertices at once per pass.

    Method: docs/methods/denoise.md#the-filter

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    sigma_c : float
        Closeness scale (mm); the neighbourhood is the ball of radius ``2 sigma_c``.
    sigma_s : float
        Similarity scale (mm), about the noise amplitude; > 0.
    iterations : int
        Passes; 0 returns a copy of ``vertices``.
    fixed : (n,) bool ndarray, optional
        Vertices that do not move (they still act as neighbours).
    pairs : (p, 2) int ndarray, optional
        Precomputed :func:`neighbour_pairs` of ``vertices`` at radius ``2 sigma_c``.
    preserve_volume : bool
        After each pass, one common shift along the normals cancels the pass's net swept
        volume; False gives Fleishman's and Grabner's filter exactly.

    Returns
    -------
    (n, 3) float ndarray
        The denoised vertex positions (the input is not modified).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.01]])
    >>> f = np.array([[0, 1, 2], [1, 3, 2]])
    >>> bool(np.allclose(bilateral_denoise(v, f, sigma_c=1.0, sigma_s=1e-6, iterations=3), v))
    True
    """
    from scipy.sparse import csr_matrix

    positions = np.array(vertices, dtype=np.float64)
    if iterations == 0 or len(positions) == 0:
        return positions
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if pairs is None:
        pairs = neighbour_pairs(positions, 2.0 * sigma_c)
    first, second = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
    n = len(positions)
    moving = np.ones(n) if fixed is None else (~np.asarray(fixed, dtype=bool)).astype(np.float64)
    # Floors at float32's smallest normal number (nothing moves below it anyway) keep
    # the weights finite; the similarity term divides before squaring so it cannot underflow.
    tiny = float(np.finfo(np.float32).tiny)
    closeness_variance = max(2.0 * sigma_c**2, tiny)
    similarity_scale = max(math.sqrt(2.0) * sigma_s, tiny)
    # Row v sums the faces around vertex v.
    around = csr_matrix((np.ones(faces.size), (faces.ravel(), np.repeat(np.arange(len(faces)), 3))),
                        shape=(n, len(faces)))
    for _ in range(iterations):
        face_normals = triangle_normals(positions, faces)
        # |cross| is twice the face area: summed raw, the normals are area-weighted.
        sums = around @ np.c_[face_normals, normal_lengths(face_normals) / 2.0 / 3.0]
        length = normal_lengths(sums[:, :3])[:, None]
        normals = np.divide(sums[:, :3], length, out=np.zeros((n, 3)), where=length > 0)
        shift = moving * _mean_heights(positions, normals, first, second, closeness_variance, similarity_scale)
        if preserve_volume:
            # Swept volume of the pass ~ sum(shift * vertex area); cancel it with a uniform shift.
            area = moving * sums[:, 3]
            shift -= moving * (shift @ area) / max(area.sum(), np.finfo(float).tiny)
        positions = positions + normals * shift[:, None]
    return positions


def _mean_heights(positions, normals, first, second, closeness_variance, similarity_scale):
    """``sum(w h) / (1 + sum(w))`` at every vertex, over the pairs (each serves both its ends)."""
    n = len(positions)
    x, y, z = positions.T.astype(np.float32)
    nx, ny, nz = normals.T.astype(np.float32)
    dx, dy, dz = x[second] - x[first], y[second] - y[first], z[second] - z[first]
    distance2 = dx * dx + dy * dy + dz * dz
    weighted, total = np.zeros(n), np.ones(n)
    for centre, sign in ((first, 1.0), (second, -1.0)):
        height = dx * nx[centre] + dy * ny[centre] + dz * nz[centre]
        if sign < 0:
            np.negative(height, out=height)
        tangent2 = np.maximum(distance2 - height * height, 0.0)
        with np.errstate(over="ignore"):
            exponent = tangent2 / closeness_variance + np.square(height / similarity_scale)
        weight = np.exp(-exponent)
        weighted += np.bincount(centre, weights=weight * height, minlength=n)
        total += np.bincount(centre, weights=weight, minlength=n)
    return weighted / total


@dataclass(frozen=True)
class ShapeChange:
    """How much denoising changed a surface's size.

    Attributes
    ----------
    area_change_percent : float
        100 (A_after - A_before) / A_before.
    swept_volume : float
        Signed volume (mm^3) between the surfaces before and after, positive where the
        surface moved towards its normals' side; exact when the two share their boundary.
        For a closed mesh it equals V_after - V_before.
    volume_change_percent : float
        Closed mesh: 100 (V_after - V_before) / V_before (Grabner, Table 2). Open
        surface: NaN, because an open surface encloses no volume; see ``swept_volume``.
    """

    area_change_percent: float
    swept_volume: float
    volume_change_percent: float


def shape_change(before: np.ndarray, after: np.ndarray, faces: np.ndarray, closed: bool,
                 area_before: float | None = None, area_after: float | None = None) -> ShapeChange:
    """Area and volume change between two vertex positions of one mesh (same boundary).

    Parameters
    ----------
    before, after : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    closed : bool
        Whether the mesh is closed (then the relative volume change is defined).
    area_before, area_after : float, optional
        The areas of ``before`` and ``after``, when already at hand.

    Returns
    -------
    ShapeChange

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(float(shape_change(v, 2 * v, f, closed=True).volume_change_percent), 9)
    700.0
    """
    area_before = triangle_areas(before, faces).sum() if area_before is None else area_before
    area_after = triangle_areas(after, faces).sum() if area_after is None else area_after
    # Same apex for both sums, so boundary terms cancel and only the motion is measured.
    centre = 0.5 * (before.min(axis=0) + before.max(axis=0))
    swept = enclosed_volume(after, faces, centre) - enclosed_volume(before, faces, centre)
    if closed:
        volume_before = enclosed_volume(before, faces)
        volume_change = 100.0 * swept / abs(volume_before) if volume_before else math.nan
    else:
        volume_change = math.nan
    return ShapeChange(100.0 * (area_after - area_before) / area_before, float(swept), volume_change)
