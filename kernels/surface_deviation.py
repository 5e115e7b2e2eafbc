"""``surface_deviation``: the deviation map between two scans of one surface (Ateshian et al. 1991, Type II).

Method: docs/methods/precision.md. The precision index over N scans is ``cartpipe precision``
(estimators in :mod:`cartpipe.stats.precision_stats`).
"""

from __future__ import annotations

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.surface_deviation import DEVIATION_METHODS, surface_deviation


@kernel(
    "surface_deviation",
    pops=[
        Input("scan", description="the scan whose vertices are measured"),
        Input("reference", description="another scan of the same surface, in the same frame (e.g. align_targets)"),
    ],
    pushes=[
        Output("scan", like="scan", adds_fields=("deviation",),
               description="the scan with `deviation` (mm, signed along its normal; NaN: no overlap)"),
        Output("reference", like="reference", description="the reference, unchanged"),
        Output("deviation_mean", ratio=False, unit="mm", description="mean signed deviation (the systematic offset)"),
        Output("deviation_sd", unit="mm", description="SD of the signed deviation"),
        Output("deviation_overlap", unit="%", description="share of the scan's vertices compared"),
    ],
    params=[
        Param("method", str, "ray", description="ray: along the vertex normal (Ateshian 1991); closest: nearest point",
              choices=DEVIATION_METHODS),
        Param("max_mm", float, 1.0, description="larger deviations count as non-overlap (NaN)", unit="mm",
              min=0, exclusive_min=True),
    ],
)
def surface_deviation_kernel(ctx, scan, reference, *, method, max_mm):
    """Signed deviation of a scan from another scan of the same surface, at every vertex.

    The Type II comparison of Ateshian et al. (1991): the "thickness" from each vertex of
    ``scan`` to ``reference``, which is zero everywhere for a perfect scanner. It is
    measured along the vertex normal both ways (``method: ray``) or to the exact closest
    point (``closest``), positive where the reference lies on the side the scan's normals
    point to. Vertices where the scans do not overlap (misses, closest points on the
    reference's border, beyond ``max_mm``) get NaN. Register the scans first (for
    example with ``align_targets``). The precision index over N scans is ``cartpipe
    precision type2``; this kernel gives the map of one pair, e.g. for ``render_map``.
    """
    found = surface_deviation(scan.vertices, scan.faces, reference.vertices, reference.faces, method=method,
                              max_distance=max_mm)
    compared = found.distance[found.valid]
    ctx.note(method=method, compared=int(compared.size), excluded_far=found.excluded_far,
             excluded_rim=found.excluded_rim)
    if compared.size < 2:
        raise KernelError(f"scan {scan.label!r} and reference {reference.label!r} overlap at {compared.size} "
                          f"vertices within {max_mm:g} mm",
                          hint="register the scans first (align_targets) or raise max_mm")
    measured = scan.with_fields(vertex={"deviation": found.distance}, step=f"surface_deviation ({method})")
    return (measured, reference, float(compared.mean()), float(compared.std(ddof=1)),
            100.0 * compared.size / scan.n_vertices)
