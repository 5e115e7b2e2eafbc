"""Accuracy and precision of a measurement system (Ateshian et al. 1991, equations (10) to (15)).

Pure estimators behind ``cartpipe precision``, and one kernel, ``surface_deviation``
(the deviation map between two scans of one surface, for a pipeline):

* accuracy against calibrated check points, after the least-squares rigid alignment
  of the two point sets: per-direction mean error and SD (eq. 10), the 95 % uncertainty
  ``U_i = t sigma_i`` (eq. 11), repeated sets pooled by RMS (Tables 1 to 3);
* the precision index of N repeated measurements from all N(N-1)/2 pairwise differences
  with ``(n - 1)(N - 1)`` degrees of freedom (eqs. 12 and 13; Type I for points, Type II
  for surfaces compared through the thickness vector between them);
* the thickness precision ``s_t = sqrt(s_b^2 + s_c^2)`` with Welch-Satterthwaite degrees of
  freedom (eqs. 14 and 15, Table 5).

For surfaces, :func:`surface_deviation` gives the thickness vector from every vertex of
one scan to another scan, and :func:`node_precision` turns the deviations into the
scanner's per-vertex noise, correcting for the interpolation on the target mesh (see its
Notes). Lengths are in whatever unit the inputs are in (mm in cartpipe).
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
        Output("deviation_mean", unit="mm", description="mean signed deviation (the systematic offset)"),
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
