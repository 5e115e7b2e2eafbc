"""``mean_thickness``: average cartilage thickness from volume and areas (Grabner et al. 2007, 3.7)."""

from __future__ import annotations

import math

from cartpipe import Input, KernelError, Output, Scalar, kernel


def mean_thickness_2v(volume: float, area_1: float, area_2: float) -> float:
    """Average thickness ``d = 2 V / (A1 + A2)`` of a thin layer.

    A layer of constant thickness d between two parallel surfaces of areas A1 and A2
    has volume ``d (A1 + A2) / 2`` to first order in d / (radius of curvature), so the
    estimate is exact for a flat slab and for concentric spheres up to ``O(d^2 / R^2)``.

    Parameters
    ----------
    volume : float
        Volume of the closed surface (mm^3).
    area_1, area_2 : float
        Areas of the two surfaces before they were stitched together (mm^2).

    Returns
    -------
    float
        In mm.

    Examples
    --------
    A 2 mm slab over 10 mm x 10 mm:

    >>> mean_thickness_2v(200.0, 100.0, 100.0)
    2.0
    """
    total = area_1 + area_2
    if not (total > 0 and math.isfinite(total)):
        raise ValueError(f"the two areas must be positive, got {area_1:g} and {area_2:g} mm^2")
    return 2.0 * volume / total


@kernel(
    "mean_thickness",
    pops=[
        Input("volume", kind=Scalar, keep=True, description="volume of the stitched closed surface"),
        Input("cartilage_area", kind=Scalar, keep=True, description="cartilage area before stitching"),
        Input("bone_area", kind=Scalar, keep=True, description="bone area before stitching"),
    ],
    pushes=[Output("mean_thickness", unit="mm", description="2 V / (A1 + A2)")],
)
def mean_thickness(ctx, volume, cartilage_area, bone_area):
    """Average cartilage thickness ``d = 2 V / (A1 + A2)`` (Grabner et al. 2007, Section 3.7).

    V is the volume of the closed surface made by ``stitch`` and A1, A2 the areas of
    the cartilage and bone surfaces as stitched (``stitch`` pushes them as
    ``cartilage_area`` and ``bone_area``). Valid when the layer is thin compared with
    the joint's radius of curvature. The three inputs stay on the stack (and in the
    results).
    """
    for scalar, unit in ((volume, "mm^3"), (cartilage_area, "mm^2"), (bone_area, "mm^2")):
        if scalar.unit != unit:
            raise KernelError(f"{scalar.name} is in {scalar.unit}, expected {unit}",
                              hint="feed mean_thickness the outputs of volume and stitch")
    try:
        return mean_thickness_2v(volume.value, cartilage_area.value, bone_area.value)
    except ValueError as exc:
        raise KernelError(str(exc), hint="stitch pushes the two areas; check that neither surface is empty") from None
