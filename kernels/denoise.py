"""``denoise``: bilateral mesh denoising (Grabner et al. 2007, 3.3 and 5.2; Fleishman et al. 2003).

Every vertex moves along its normal by the bilateral-weighted mean height of its
neighbours within a ball of radius 2 sigma_c: a closeness weight on the distance
in the tangent plane and a similarity weight on the height along the normal, so
noise (small heights) is averaged away while features (large heights) are kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from cartpipe import Input, Output, Param, kernel
from cartpipe.geometry.vertex_geometry import mean_edge_length, vertex_areas, vertex_normals
from cartpipe.geometry.topology import directed_edges
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.enclosed_volume import enclosed_volume

#: Grabner et al. 2007, Section 5.2: sigma_s = 0.03 mm (sigma_c = the mean vertex distance, 0.18 mm there).
PAPER_SIGMA_S_MM = 0.03


def border_vertex_mask(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n,) bool: vertices on the border, found as those with more neighbours than faces.

    Around an interior manifold vertex faces and neighbours alternate in a closed fan
    (as many of each); an open fan has one neighbour more. Counting needs one sparse
    conversion, about four times faster than finding the boundary edges by sorting.

    Examples
    --------
    >>> border_vertex_mask(np.array([[0, 1, 2], [0, 2, 3]]), 4).tolist()
    [True, True, True, True]
    """
    edges = directed_edges(faces)
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])),
                       shape=(n_vertices, n_vertices)).tocsr()
    neighbours = np.diff((graph + graph.T).tocsr().indptr)
    return neighbours > np.bincount(faces.ravel(), minlength=n_vertices)


def neighbour_pairs(vertices: np.ndarray, radius: float) -> np.ndarray:
    """(p, 2) int ndarray of vertex pairs ``i < j`` closer than ``radius`` (a k-d tree ball query)."""
    return cKDTree(vertices).query_pairs(radius, output_type="ndarray")


def bilateral_denoise(vertices, faces, *, sigma_c, sigma_s, iterations, fixed=None, pairs=None,
                      preserve_volume=True):
    """Fleishman, Drori & Cohen-Or (2003) bilateral denoising, all vertices at once per pass.

    For vertex ``v`` with unit normal ``n`` and each neighbour ``q`` within
    ``2 sigma_c``: height ``h = n . (q - v)``, tangent distance ``t = sqrt(|q - v|^2 - h^2)``,
    weight ``w = exp(-t^2 / 2 sigma_c^2) exp(-h^2 / 2 sigma_s^2)``; ``v`` moves to
    ``v + n sum(w h) / (1 + sum(w))``. The 1 is the vertex itself (h = 0, w = 1), as
    the centre pixel of an image bilateral filter: it keeps the update finite for an
    isolated vertex and makes it vanish as ``sigma_s -> 0``. Normals are recomputed
    from the current mesh each pass.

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
        Neighbourhoods are found once, from the input positions: a pass moves a
        vertex by about the noise amplitude, far less than the radius.
    preserve_volume : bool
        After each pass, shift the moving vertices by one common distance along their
        normals so that the pass sweeps no net volume (to first order). This is the
        open-surface form of Desbrun et al.'s (1999) volume-preserving rescaling: it
        cancels the filter's overall shrinkage on curved surfaces, not its local
        variation with curvature. False gives Fleishman's and Grabner's filter exactly.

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
    positions = np.array(vertices, dtype=np.float64)
    if iterations == 0 or len(positions) == 0:
        return positions
    if pairs is None:
        pairs = neighbour_pairs(positions, 2.0 * sigma_c)
    first, second = pairs[:, 0], pairs[:, 1]
    # Each pair serves both ends: every pair appears once with each end as the centre.
    centre = np.concatenate([first, second])
    n = len(positions)
    moving = np.ones(n) if fixed is None else (~np.asarray(fixed, dtype=bool)).astype(np.float64)
    # Floors at float32's smallest normal number (nothing moves below it anyway) keep
    # the weights finite; the similarity term divides before squaring so it cannot underflow.
    tiny = float(np.finfo(np.float32).tiny)
    closeness_variance = max(2.0 * sigma_c**2, tiny)
    similarity_scale = max(math.sqrt(2.0) * sigma_s, tiny)
    for _ in range(iterations):
        normals = vertex_normals(positions, faces)
        # The per-pair work runs in float32 (half the memory traffic; heights of a few
        # tenths of a mm keep ~1e-6 mm): positions and the result stay float64.
        # np.take is about twice as fast as fancy indexing for these row gathers.
        near = positions.astype(np.float32)
        facing = normals.astype(np.float32)
        offset = np.take(near, second, axis=0) - np.take(near, first, axis=0)
        distance2 = np.einsum("ij,ij->i", offset, offset)
        height = np.concatenate([np.einsum("ij,ij->i", offset, np.take(facing, first, axis=0)),
                                 -np.einsum("ij,ij->i", offset, np.take(facing, second, axis=0))])
        tangent2 = np.maximum(np.concatenate([distance2, distance2]) - height * height, 0.0)
        with np.errstate(over="ignore"):
            exponent = tangent2 / closeness_variance + np.square(height / similarity_scale)
        weight = np.exp(-exponent)
        weighted = np.bincount(centre, weights=weight * height, minlength=n)
        total = 1.0 + np.bincount(centre, weights=weight, minlength=n)
        shift = moving * weighted / total
        if preserve_volume:
            # Swept volume of the pass ~ sum(shift * vertex area); cancel it with a uniform shift.
            area = moving * vertex_areas(positions, faces)
            shift -= moving * (shift @ area) / max(area.sum(), np.finfo(float).tiny)
        positions = positions + normals * shift[:, None]
    return positions


@dataclass(frozen=True)
class ShapeChange:
    """How much denoising changed a surface's size.

    Attributes
    ----------
    area_change_percent : float
        100 (A_after - A_before) / A_before.
    swept_volume : float
        Signed volume (mm^3) between the surfaces before and after, positive where the
        surface moved towards its normals' side. With the border fixed the two surfaces
        share their boundary, so this is exact (the divergence theorem on the closed
        surface they form). For a closed mesh it equals V_after - V_before.
    volume_change_percent : float
        Closed mesh: 100 (V_after - V_before) / V_before (Grabner, Table 2). Open
        surface: NaN, because an open surface encloses no volume; see ``swept_volume``.
    """

    area_change_percent: float
    swept_volume: float
    volume_change_percent: float


def shape_change(before: np.ndarray, after: np.ndarray, faces: np.ndarray, closed: bool) -> ShapeChange:
    """Area and volume change between two vertex positions of one mesh (same boundary).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(float(shape_change(v, 2 * v, f, closed=True).volume_change_percent), 9)
    700.0
    """
    area_before = triangle_areas(before, faces).sum()
    area_after = triangle_areas(after, faces).sum()
    # Same apex for both sums, so boundary terms cancel and only the motion is measured.
    centre = 0.5 * (before.min(axis=0) + before.max(axis=0))
    swept = _signed_cone_volume(after - centre, faces) - _signed_cone_volume(before - centre, faces)
    if closed:
        volume_before = enclosed_volume(before, faces)
        volume_change = 100.0 * swept / abs(volume_before) if volume_before else math.nan
    else:
        volume_change = math.nan
    return ShapeChange(100.0 * (area_after - area_before) / area_before, float(swept), volume_change)


def _placed(positions, index, moved):
    positions[index] = moved
    return positions


def _signed_cone_volume(points, faces):
    a, b, c = (points[faces[:, i]] for i in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


@kernel(
    "denoise",
    pops=[Input("mesh", description="noisy surface")],
    pushes=[
        Output("mesh", like="mesh", description="the denoised surface"),
        Output("denoise_area_change", unit="%", description="100 (area after - area before) / area before"),
        Output("denoise_volume_change", unit="%",
               description="closed mesh: relative enclosed-volume change; open surface: NaN (see swept volume)"),
        Output("denoise_swept_volume", unit="mm^3",
               description="signed volume between the surfaces before and after (negative: moved against normals)"),
    ],
    params=[
        Param("iterations", int, 1, unit="count", min=0, max=100, description="filter passes (0: the mesh is unchanged)"),
        Param("sigma_c_mm", float, 0.0, unit="mm", min=0,
              description="closeness scale; neighbours within 2 sigma_c; 0 = the mean edge length"),
        Param("sigma_s_mm", float, PAPER_SIGMA_S_MM, unit="mm", min=0, exclusive_min=True,
              description="similarity scale, about the noise amplitude (Grabner 5.2: 0.03 mm)"),
        Param("preserve_volume", bool, True,
              description="cancel each pass's net swept volume by a uniform normal shift; false: the "
                          "paper's filter, which shrinks curved surfaces"),
    ],
)
def denoise(ctx, mesh, *, iterations, sigma_c_mm, sigma_s_mm, preserve_volume):
    """Bilateral mesh denoising (Fleishman, Drori & Cohen-Or 2003), as Grabner et al. 2007, 3.3.

    Each pass moves every vertex along its (area-weighted) normal by the
    bilateral-weighted mean height of the vertices within 2 ``sigma_c_mm``:
    closeness weight ``exp(-t^2 / 2 sigma_c^2)`` on the distance t in the tangent
    plane, similarity weight ``exp(-h^2 / 2 sigma_s^2)`` on the height h along the
    normal; the vertex itself counts with weight 1. Defaults follow Grabner 5.2:
    ``sigma_c`` = the mean edge length (0.18 mm on their scans), ``sigma_s`` = 0.03 mm.

    The paper's filter shrinks curved surfaces a little every pass (the mean
    height of a neighbourhood on a convex surface lies below its tangent plane):
    on a strongly domed layer, 5 passes take 0.19 % off the cartilage volume,
    more than the noise itself biases it. So by default (``preserve_volume:
    true``) each pass is followed by one common shift along the normals that
    cancels the pass's net swept volume (the open-surface form of Desbrun et al.
    1999, which Grabner 2.5 cites); the noise is removed just as well (the shift
    is under 1e-3 mm per pass). ``preserve_volume: false`` is the paper's filter
    exactly, to reproduce its Table 2.

    Boundary vertices do not move. Their neighbourhood is one-sided, so any
    error in their normal tilts the mean height and would pull the border in or
    out; fixing them keeps the scanned border (which stitching uses) in place and
    makes the swept volume exact.

    Shrinkage is reported as in Grabner's Table 2: ``denoise_area_change`` (%),
    ``denoise_volume_change`` (% of the enclosed volume, for a closed mesh; NaN
    for an open surface, whose volume is only defined after stitching) and
    ``denoise_swept_volume`` (mm^3, signed; for a closed mesh it is the volume
    change itself). To see the effect on cartilage volume, run the volume
    pipeline with and without this step (``pipelines/denoise-study.yaml``).
    Vertex fields are carried unchanged (listed as ``fields_from_before`` in the
    step report): distances computed before denoising describe the old positions,
    so compute fields after this step.
    """
    faces = mesh.faces
    fixed = border_vertex_mask(faces, mesh.n_vertices)
    closed = not fixed.any()
    if iterations == 0:  # a pipeline's "denoising off": nothing to measure or report but that
        ctx.note(iterations=0)
        return mesh, 0.0, 0.0 if closed else math.nan, 0.0
    # Parts paired by pair_parts (two tibial plateaus) are denoised one by one, each with its own
    # spacing and its own volume correction, exactly as if it had been scanned alone.
    pair = mesh.face_fields.get("pair")
    parts = [np.ones(mesh.n_faces, dtype=bool)] if pair is None else [pair == p for p in np.unique(pair)]
    positions, sigmas, n_pairs = np.array(mesh.vertices, dtype=np.float64), [], 0
    for face_mask in parts:
        part, index = mesh.submesh(face_mask, return_vertex_index=True) if len(parts) > 1 else (mesh, None)
        sigma_c = sigma_c_mm or mean_edge_length(part.vertices, part.faces)
        pairs = neighbour_pairs(part.vertices, 2.0 * sigma_c)
        moved = bilateral_denoise(part.vertices, part.faces, sigma_c=sigma_c, sigma_s=sigma_s_mm,
                                  iterations=iterations, fixed=border_vertex_mask(part.faces, part.n_vertices),
                                  pairs=pairs, preserve_volume=preserve_volume)
        positions = moved if index is None else _placed(positions, index, moved)
        sigmas.append(sigma_c)
        n_pairs += len(pairs)
    sigma_c = sigmas[0] if len(sigmas) == 1 else float(np.mean(sigmas))
    change = shape_change(mesh.vertices, positions, faces, closed)
    displacement = np.linalg.norm(positions - mesh.vertices, axis=1)
    ctx.note(iterations=iterations, sigma_c_mm=sigma_c, sigma_s_mm=sigma_s_mm, preserve_volume=preserve_volume,
             neighbourhood_radius_mm=2.0 * sigma_c,
             mean_neighbours=2.0 * n_pairs / max(mesh.n_vertices, 1), parts_denoised=len(parts),
             boundary_vertices_fixed=int(fixed.sum()), closed=closed,
             mean_displacement_mm=float(displacement.mean()), max_displacement_mm=float(displacement.max()),
             fields_from_before=sorted(mesh.vertex_fields))
    ctx.log(f"{mesh.label}: {iterations} passes, area {change.area_change_percent:+.3f} %, "
            f"swept volume {change.swept_volume:+.4f} mm^3")
    denoised = mesh.replace(vertices=positions, step=f"denoise ({iterations} passes, sigma_c {sigma_c:.4g} mm, "
                                        f"sigma_s {sigma_s_mm:.4g} mm)")
    return denoised, change.area_change_percent, change.volume_change_percent, change.swept_volume
