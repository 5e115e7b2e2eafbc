"""``thickness_stats``: summary statistics of a thickness map (Ateshian et al. 1991, Table 6).

Method: ``docs/methods/thickness.md`` (statistics of a map); the computation is
:mod:`cartpipe.stats.field_statistics`.
"""

from __future__ import annotations

from cartpipe import Input, Output, Param, kernel
from cartpipe.geometry.vertex_geometry import vertex_areas
from cartpipe.stats.field_statistics import STAT_NAMES, field_statistics, region_statistics
from cartpipe.kernels._support import vertex_scalar_field


#: A plain (per-vertex) mean this far from the area-weighted mean is warned about: the real joints'
#: meshes differ by at most 1.7 % (m3 left hip), a decimated tibia bone by 15 %.
UNEVEN_MEAN_SHARE = 0.05


@kernel(
    "thickness_stats",
    pops=[Input("mesh", keep=True, requires_fields=("thickness",),
                description="mesh carrying a per-vertex thickness (left on the stack)")],
    pushes=[
        Output("thickness_mean", unit="mm", description="mean over the vertices with a value (unweighted)"),
        Output("thickness_sd", unit="mm", description="standard deviation (population, weighted as `weighting`)"),
        Output("thickness_min", unit="mm", description="smallest value"),
        Output("thickness_max", unit="mm", description="largest value"),
        Output("thickness_cov", unit="%", description="coefficient of variation, sd / weighted mean (Table 6)"),
        Output("thickness_area_weighted_mean", unit="mm", description="mean over the surface area"),
        Output("thickness_p05", unit="mm", description="5th percentile (weighted as `weighting`)"),
        Output("thickness_p25", unit="mm", description="25th percentile"),
        Output("thickness_median", unit="mm", description="50th percentile"),
        Output("thickness_p75", unit="mm", description="75th percentile"),
        Output("thickness_p95", unit="mm", description="95th percentile"),
        Output("thickness_valid_fraction", unit="%", description="share of the vertices with a value"),
    ],
    params=[
        Param("field", str, "thickness", description="per-vertex field to summarise (its values in mm)"),
        Param("weighting", str, "area", description="weights of sd, cov and percentiles: vertex area or 1 per vertex",
              choices=("area", "vertex")),
    ],
)
def thickness_stats(ctx, mesh, *, field, weighting):
    """Mean, SD, min, max, coefficient of variation and percentiles of a thickness map.

    The statistics of Ateshian et al. (1991, Table 6) of the measured surface:
    ``thickness_mean`` is the plain mean over the vertices (their "mean over the
    nodes"), ``thickness_area_weighted_mean`` weights each vertex by a third of the
    area of its faces, so densely and sparsely meshed parts count by their area.
    With ``weighting: area`` (default) the SD, the CoV (SD / area-weighted mean) and
    the 5/25/50/75/95th percentiles are area-weighted too: statistics of the surface,
    not of the mesh. ``weighting: vertex`` gives the node statistics (one weight per
    vertex; SD / plain mean). Vertices whose value is NaN (rays that missed) are
    excluded; the share that had a value is pushed as ``thickness_valid_fraction``.

    When the mesh carries a per-face field ``region`` (e.g. medial/lateral), the
    same statistics per region go into the step report (``regions``); likewise per pair
    of parts (``parts``, numbered from 1) when it carries the face field ``pair`` (``pair_parts``'
    pairs, or the part of the cartilage the rays of ``thickness`` meet: e.g. the two tibial plateaus).

    ``field`` picks another per-vertex field (e.g. one saved under a different
    name); the results keep the ``thickness_`` names: rename them with ``as:``.
    """
    values = vertex_scalar_field(mesh, field, "thickness_stats")
    face_areas = mesh.face_areas
    stats = field_statistics(values, vertex_areas(mesh.vertices, mesh.faces, face_areas), weighting=weighting)
    ctx.note(field=field, weighting=weighting, n_valid=stats["n_valid"], n_nan=stats["n_nan"])
    if stats["n_valid"] == 0:
        ctx.warn(f"field {field!r} of mesh {mesh.label!r} holds no valid value: every statistic is NaN")
    plain, by_area = stats["mean"], stats["area_weighted_mean"]
    if abs(plain - by_area) > UNEVEN_MEAN_SHARE * abs(by_area):
        # The plain mean counts vertices, so it follows the meshing: a tibia whose bone was decimated
        # (dense at the rim, where the layer is thin) read 1.338 mm against 1.572 before (area: 1.578).
        ctx.warn(f"the plain mean over the vertices, {plain:.4g} mm, differs from the area-weighted mean, "
                 f"{by_area:.4g} mm, by {100 * abs(plain / by_area - 1):.0f} %: the mesh of {mesh.label!r} is much "
                 "denser in some parts than others, so thickness_mean weighs them by their vertex count; report "
                 "thickness_area_weighted_mean (a statistic of the surface, not of its meshing)")
    if "region" in mesh.face_fields:
        regions = region_statistics(values, mesh.vertices, mesh.faces, mesh.face_fields["region"],
                                    weighting=weighting, face_areas=face_areas)
        ctx.note(regions=regions)
    if "pair" in mesh.face_fields:
        parts = region_statistics(values, mesh.vertices, mesh.faces, mesh.face_fields["pair"] + 1,
                                  weighting=weighting, face_areas=face_areas)
        parts.pop("0", None)  # faces no ray attributes to a part (pair -1): off the map's parts
        ctx.note(parts=parts)
    return tuple(stats[name] for name in STAT_NAMES)
