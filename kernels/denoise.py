"""``denoise``: bilateral mesh denoising (Grabner et al. 2007, 3.3 and 5.2; Fleishman et al. 2003).

Method: docs/methods/denoise.md (cartpipe.geometry.denoise).
"""

from __future__ import annotations

import math

import numpy as np

from cartpipe import Input, Output, Param, kernel
from cartpipe.geometry.areas import normal_lengths
from cartpipe.geometry.denoise import PAPER_SIGMA_S_MM, bilateral_denoise, neighbour_pairs, shape_change
from cartpipe.geometry.vertex_geometry import mean_edge_length


@kernel(
    "denoise",
    pops=[Input("mesh", description="noisy surface")],
    pushes=[
        Output("mesh", like="mesh", description="the denoised surface"),
        Output("denoise_area_change", ratio=False, unit="%", description="100 (area after - area before) / area before"),
        Output("denoise_volume_change", ratio=False, unit="%",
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
    """Remove scanner noise from a surface while keeping its features (bilateral filter, Grabner 3.3).

    ``iterations`` passes of the bilateral filter, by default volume-preserving; the border
    stays in place, parts paired by ``pair_parts`` are denoised one by one.

    Pushes the shrinkage as in Grabner's Table 2: ``denoise_area_change`` (%),
    ``denoise_volume_change`` (% of the enclosed volume of a closed mesh; NaN for an open
    surface) and ``denoise_swept_volume`` (mm^3, signed). Vertex fields are carried
    unchanged (``fields_from_before`` in the step report): compute fields after this step.
    See docs/methods/denoise.md.
    """
    fixed = mesh.boundary_vertex_mask
    closed = not fixed.any()
    if iterations == 0:  # a pipeline's "denoising off": nothing to measure or report but that
        ctx.note(iterations=0)
        return mesh, 0.0, 0.0 if closed else math.nan, 0.0
    # Parts paired by pair_parts (two tibial plateaus) are denoised one by one, each with its own
    # spacing and its own volume correction, exactly as if it had been scanned alone.
    pair = mesh.face_fields.get("pair")
    parts = [None] if pair is None or len(np.unique(pair)) < 2 else [pair == p for p in np.unique(pair)]
    positions, sigmas, n_pairs = np.array(mesh.vertices, dtype=np.float64), [], 0
    normals_before = mesh.face_normal_vectors  # the first pass's face normals, and the area before
    for face_mask in parts:
        part, index = (mesh, None) if face_mask is None else mesh.submesh(face_mask, return_vertex_index=True)
        sigma_c = sigma_c_mm or mean_edge_length(part.vertices, part.faces)
        pairs = neighbour_pairs(part.vertices, 2.0 * sigma_c)
        # A part keeps its faces in the mesh's order, so its face normals are a mask of the mesh's.
        moved = bilateral_denoise(part.vertices, part.faces, sigma_c=sigma_c, sigma_s=sigma_s_mm,
                                  iterations=iterations, fixed=part.boundary_vertex_mask, pairs=pairs,
                                  preserve_volume=preserve_volume,
                                  face_normal_vectors=normals_before if face_mask is None else normals_before[face_mask])
        if index is None:
            positions = moved
        else:
            positions[index] = moved
        sigmas.append(sigma_c)
        n_pairs += len(pairs)
    sigma_c = sigmas[0] if len(sigmas) == 1 else float(np.mean(sigmas))
    denoised = mesh.replace(vertices=positions, step=f"denoise ({iterations} passes, sigma_c {sigma_c:.4g} mm, "
                                                     f"sigma_s {sigma_s_mm:.4g} mm)")
    # The denoised mesh keeps its topology, its face normal vectors (the swept volume needs them)
    # and its face areas (stitch reports them), the same numbers Mesh.face_areas would compute
    # from a second cross product: triangle_areas is normal_lengths(triangle_normals) / 2.
    normals_after = denoised.face_normal_vectors
    denoised.fact("face_areas", lambda: _read_only(normal_lengths(normals_after) / 2.0))
    change = shape_change(mesh.vertices, positions, mesh.faces, closed, area_after=denoised.area,
                          normals_before=normals_before, normals_after=normals_after)
    displacement = np.linalg.norm(positions - mesh.vertices, axis=1)
    ctx.note(iterations=iterations, sigma_c_mm=sigma_c, sigma_s_mm=sigma_s_mm, preserve_volume=preserve_volume,
             neighbourhood_radius_mm=2.0 * sigma_c,
             mean_neighbours=2.0 * n_pairs / max(mesh.n_vertices, 1), parts_denoised=len(parts),
             boundary_vertices_fixed=int(fixed.sum()), closed=closed,
             mean_displacement_mm=float(displacement.mean()), max_displacement_mm=float(displacement.max()),
             fields_from_before=sorted(mesh.vertex_fields))
    ctx.log(f"{mesh.label}: {iterations} passes, area {change.area_change_percent:+.3f} %, "
            f"swept volume {change.swept_volume:+.4f} mm^3")
    return denoised, change.area_change_percent, change.volume_change_percent, change.swept_volume


def _read_only(array):
    array.flags.writeable = False
    return array
