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
import os
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import normal_lengths, triangle_normals

#: Grabner et al. 2007, Section 5.2: sigma_s = 0.03 mm (sigma_c = the mean vertex distance, 0.18 mm there).
PAPER_SIGMA_S_MM = 0.03


def neighbour_pairs(vertices: np.ndarray, radius: float) -> np.ndarray:
    """(p, 2) int ndarray of vertex pairs ``i < j`` at most ``radius`` apart (a k-d tree ball query).

    The pairs come in the tree's order, not sorted.

    Examples
    --------
    >>> neighbour_pairs(np.array([[0., 0, 0], [1, 0, 0], [5, 0, 0]]), 2.0).tolist()
    [[0, 1]]
    """
    from scipy.spatial import cKDTree

    # The sliding-midpoint tree builds in half the time of the median-split one and finds the
    # same pairs (a ball query is exact either way): 15 % faster in all at 150k vertices. (Two
    # half searches on two threads saved a third of the wall time but left 45 MB more peak
    # memory in the worker thread's heap.)
    pairs = cKDTree(vertices, balanced_tree=False).query_pairs(radius, output_type="ndarray")
    return pairs.reshape(-1, 2)


def bilateral_denoise(vertices, faces, *, sigma_c, sigma_s, iterations, fixed=None, pairs=None,
                      preserve_volume=True, face_normal_vectors=None):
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
    face_normal_vectors : (m, 3) float ndarray, optional
        :func:`~cartpipe.geometry.areas.triangle_normals` of ``vertices``, when already at
        hand (``Mesh.face_normal_vectors``): the first pass then does not compute them again.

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
    n = len(positions)
    moving = np.ones(n) if fixed is None else (~np.asarray(fixed, dtype=bool)).astype(np.float64)
    # Floors at float32's smallest normal number (nothing moves below it anyway) keep
    # the weights finite; the similarity term divides before squaring so it cannot underflow.
    tiny = float(np.finfo(np.float32).tiny)
    heights = _MeanHeights(pairs, n, closeness_variance=max(2.0 * sigma_c**2, tiny),
                           similarity_scale=max(math.sqrt(2.0) * sigma_s, tiny))
    # Row v sums the faces around vertex v.
    around = csr_matrix((np.ones(faces.size), (faces.ravel(), np.repeat(np.arange(len(faces)), 3))),
                        shape=(n, len(faces)))
    coordinates = np.ascontiguousarray(positions.T)  # (3, n): contiguous columns for the gathers
    face_facts = np.empty((len(faces), 4))  # the face normal vectors, then a third of each face's area
    with _second_thread() as pool:
        for iteration in range(iterations):
            if iteration == 0 and face_normal_vectors is not None:
                face_facts[:, :3] = face_normal_vectors
            else:
                face_facts[:, :3] = triangle_normals(coordinates.T, faces)
            # |cross| is twice the face area: summed raw, the normals are area-weighted.
            face_facts[:, 3] = normal_lengths(face_facts[:, :3]) / 2.0 / 3.0
            sums = around @ face_facts
            length = normal_lengths(sums[:, :3])[:, None]
            normals = np.divide(sums[:, :3], length, out=np.zeros((n, 3)), where=length > 0)
            shift = moving * heights(coordinates, normals, pool)
            if preserve_volume:
                # Swept volume of the pass ~ sum(shift * vertex area); cancel it with a uniform shift.
                area = moving * sums[:, 3]
                shift -= moving * (shift @ area) / max(area.sum(), np.finfo(float).tiny)
            coordinates += normals.T * shift
    return np.ascontiguousarray(coordinates.T)


def _second_thread():
    """A one-worker thread pool when this process may use two cores or more, else a null context.

    The results do not depend on it: the threads write disjoint blocks of the same arrays.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        cores = os.cpu_count() or 1
    return ThreadPoolExecutor(max_workers=1) if cores > 1 else nullcontext(None)


class _MeanHeights:
    """``sum(w h) / (1 + sum(w))`` at every vertex, over the pairs (each serves both its ends).

    The arithmetic runs in float32 on blocks of pairs small enough to stay in the processor's
    cache (each pass streams the pair indices once instead of once per operation), into
    buffers allocated once; the sums over each vertex's pairs are float64.
    """

    BLOCK = 32768

    def __init__(self, pairs, n, *, closeness_variance, similarity_scale):
        self.first = np.ascontiguousarray(pairs[:, 0], dtype=np.intp)
        self.second = np.ascontiguousarray(pairs[:, 1], dtype=np.intp)
        self.n = n
        self.closeness_variance = np.float32(closeness_variance)
        self.similarity_scale = np.float32(similarity_scale)
        # weight and weight * height of every pair, seen from its first and its second vertex
        self.terms = np.empty((2, 2, len(self.first)), dtype=np.float32)
        self.scratch = np.empty((2, 8, min(self.BLOCK, len(self.first))), dtype=np.float32)  # one per thread

    def __call__(self, coordinates, normals, pool=None):
        """The mean heights at ``coordinates`` (3, n) with unit ``normals`` (n, 3).

        With a thread ``pool``, its worker takes the second half of the blocks: the array
        operations release the GIL, so on two cores a pass takes little more than half the time.
        """
        # Only differences of coordinates enter: taken about the bounding box's centre, float32 keeps
        # them to its precision relative to the mesh size, not to the distance from the origin (a CT hip
        # ~850 mm from it: 3.8e-5 mm off after a translation by 1000 mm, 1.2e-6 mm centred).
        centre = 0.5 * (coordinates.min(axis=1) + coordinates.max(axis=1)) if coordinates.size else 0.0
        x = (coordinates - np.reshape(centre, (-1, 1))).astype(np.float32)
        nrm = np.ascontiguousarray(normals.T, dtype=np.float32)
        first, second, terms = self.first, self.second, self.terms
        starts = range(0, len(first), self.BLOCK)
        if pool is None or len(starts) < 2:
            self._blocks(x, nrm, starts, self.scratch[0])
        else:
            half = len(starts) // 2
            other = pool.submit(self._blocks, x, nrm, starts[half:], self.scratch[1])
            self._blocks(x, nrm, starts[:half], self.scratch[0])
            other.result()
        n = self.n
        weighted = np.bincount(first, weights=terms[0, 1], minlength=n)
        weighted += np.bincount(second, weights=terms[1, 1], minlength=n)
        total = np.ones(n)
        total += np.bincount(first, weights=terms[0, 0], minlength=n)
        total += np.bincount(second, weights=terms[1, 0], minlength=n)
        return weighted / total

    def _blocks(self, x, nrm, starts, scratch):
        """Weights and weighted heights of the pairs in the blocks beginning at ``starts``."""
        first, second, terms = self.first, self.second, self.terms
        for lo in starts:
            hi = min(lo + self.BLOCK, len(first))
            ends = first[lo:hi], second[lo:hi]
            block = scratch[:, :hi - lo]
            offset, gathered, product, distance2, height = block[0:3], block[3], block[4], block[5], block[6]
            for axis in range(3):
                np.take(x[axis], ends[1], out=gathered, mode="clip")  # indices are valid: no check
                np.take(x[axis], ends[0], out=product, mode="clip")
                np.subtract(gathered, product, out=offset[axis])
            np.multiply(offset[0], offset[0], out=distance2)
            for axis in (1, 2):
                np.multiply(offset[axis], offset[axis], out=product)
                distance2 += product
            for side, centre in enumerate(ends):
                # h = n(centre) . (other - centre); the pair's offset points from first to second.
                np.take(nrm[0], centre, out=gathered, mode="clip")
                np.multiply(offset[0], gathered, out=height)
                for axis in (1, 2):
                    np.take(nrm[axis], centre, out=gathered, mode="clip")
                    np.multiply(offset[axis], gathered, out=product)
                    height += product
                if side:
                    np.negative(height, out=height)
                # exponent = max(|q - v|^2 - h^2, 0) / 2 sigma_c^2 + (h / (sqrt 2 sigma_s))^2
                exponent = block[7]
                np.multiply(height, height, out=exponent)
                np.subtract(distance2, exponent, out=exponent)
                np.maximum(exponent, np.float32(0.0), out=exponent)
                with np.errstate(over="ignore"):  # at the floors: an infinite exponent, a zero weight
                    np.divide(exponent, self.closeness_variance, out=exponent)
                    np.divide(height, self.similarity_scale, out=product)
                    np.multiply(product, product, out=product)
                exponent += product
                np.negative(exponent, out=exponent)
                weight = terms[side, 0, lo:hi]
                np.exp(exponent, out=weight)
                np.multiply(weight, height, out=terms[side, 1, lo:hi])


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
                 area_before: float | None = None, area_after: float | None = None,
                 normals_before: np.ndarray | None = None, normals_after: np.ndarray | None = None) -> ShapeChange:
    """Area and volume change between two vertex positions of one mesh (same boundary).

    Parameters
    ----------
    before, after : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    closed : bool
        Whether the mesh is closed (then the relative volume change is defined).
    area_before, area_after : float, optional
        The areas of ``before`` and ``after``, when already at hand.
    normals_before, normals_after : (m, 3) float ndarray, optional
        :func:`~cartpipe.geometry.areas.triangle_normals` of ``before`` and ``after``, when
        already at hand (``Mesh.face_normal_vectors``); computed here otherwise.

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
    faces = np.asarray(faces)
    normals_before = triangle_normals(before, faces) if normals_before is None else normals_before
    normals_after = triangle_normals(after, faces) if normals_after is None else normals_after
    area_before = (normal_lengths(normals_before) / 2.0).sum() if area_before is None else area_before
    area_after = (normal_lengths(normals_after) / 2.0).sum() if area_after is None else area_after
    # Same apex for both sums, so boundary terms cancel and only the motion is measured.
    centre = 0.5 * (before.min(axis=0) + before.max(axis=0))
    volume_before = _cone_volume(before, faces, normals_before, centre)
    swept = _cone_volume(after, faces, normals_after, centre) - volume_before
    if closed:
        # The apex of enclosed_volume is this bounding-box centre too.
        volume_change = 100.0 * swept / abs(volume_before) if volume_before else math.nan
    else:
        volume_change = math.nan
    return ShapeChange(100.0 * (area_after - area_before) / area_before, float(swept), volume_change)


def _cone_volume(vertices, faces, normals, centre) -> float:
    """:func:`~cartpipe.geometry.enclosed_volume.enclosed_volume` about ``centre``, from the face normals.

    The tetrahedron over face (a, b, c) has 6 V = (a - o) . ((b - o) x (c - o)) =
    (a - o) . ((b - a) x (c - a)): one dot product per face with the cross product at hand.
    """
    first = np.asarray(faces)[:, 0]
    triple = None
    for axis in range(3):
        term = (vertices[:, axis] - centre[axis])[first] * normals[:, axis]
        triple = term if triple is None else triple + term
    return float(triple.sum() / 6.0)
