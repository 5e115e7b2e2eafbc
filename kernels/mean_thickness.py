"""``mean_thickness``: average cartilage thickness from volume and areas (Grabner et al. 2007, 3.7).

Method: ``docs/methods/volume-area.md``; the formula is :func:`cartpipe.geometry.mean_thickness.mean_thickness_2v`.
"""

from __future__ import annotations

from cartpipe import Input, KernelError, Output, Param, Scalar, kernel
from cartpipe.geometry.mean_thickness import mean_thickness_2v

# Anatomical sizes (human joints): cartilage is 0.5-7 mm thick (a mean under 0.01 mm or
# over 10 mm is not a cartilage layer); a joint's cartilage covers 500-12000 mm^2 (the
# femur's the most), so an area under 1 mm^2 or over 50000 mm^2 is the wrong units or
# the wrong surface.
MIN_AREA_MM2, MAX_AREA_MM2 = 1.0, 5.0e4
MIN_MEAN_THICKNESS_MM, MAX_MEAN_THICKNESS_MM = 0.01, 10.0


@kernel(
    "mean_thickness",
    pops=[
        Input("volume", kind=Scalar, keep=True, description="volume of the stitched closed surface"),
        Input("cartilage_area", kind=Scalar, keep=True, description="cartilage area before stitching"),
        Input("bone_area", kind=Scalar, keep=True, description="bone area before stitching"),
    ],
    pushes=[Output("mean_thickness", unit="mm", description="2 V / (A1 + A2)")],
    params=[
        Param("min_area_mm2", float, MIN_AREA_MM2, unit="mm^2", min=0.0,
              description="smallest plausible cartilage (and bone) area as stitched"),
        Param("max_area_mm2", float, MAX_AREA_MM2, unit="mm^2", min=0.0,
              description="largest plausible cartilage (and bone) area as stitched"),
        Param("min_mean_thickness_mm", float, MIN_MEAN_THICKNESS_MM, unit="mm", min=0.0,
              description="thinnest plausible mean cartilage thickness"),
        Param("max_mean_thickness_mm", float, MAX_MEAN_THICKNESS_MM, unit="mm", min=0.0,
              description="thickest plausible mean cartilage thickness"),
    ],
)
def mean_thickness(ctx, volume, cartilage_area, bone_area, *, min_area_mm2=MIN_AREA_MM2,
                   max_area_mm2=MAX_AREA_MM2, min_mean_thickness_mm=MIN_MEAN_THICKNESS_MM,
                   max_mean_thickness_mm=MAX_MEAN_THICKNESS_MM):
    """Average cartilage thickness ``d = 2 V / (A1 + A2)`` (Grabner et al. 2007, Section 3.7).

    V is the volume of the closed surface made by ``stitch`` and A1, A2 the areas ``stitch``
    pushes (``cartilage_area``, ``bone_area``); the three inputs stay on the stack. Results
    outside anatomical sizes stop the run (exit 2). Method: docs/methods/volume-area.md#mean-thickness.
    """
    for scalar, unit in ((volume, "mm^3"), (cartilage_area, "mm^2"), (bone_area, "mm^2")):
        if scalar.unit != unit:
            raise KernelError(f"{scalar.name} is in {scalar.unit}, expected {unit}",
                              hint="feed mean_thickness the outputs of volume and stitch")
    try:
        thickness = mean_thickness_2v(volume.value, cartilage_area.value, bone_area.value)
    except ValueError as exc:
        raise KernelError(str(exc), hint="stitch pushes the two areas; check that neither surface is empty") from None
    figures = (f"V = {volume.value:.4g} mm^3, A1 = {cartilage_area.value:.4g} mm^2, "
               f"A2 = {bone_area.value:.4g} mm^2, 2V/(A1+A2) = {thickness:.4g} mm")
    implausible = [f"{scalar.name} {scalar.value:.4g} mm^2 is {relation} {name} = {bound:g} mm^2"
                   for scalar in (cartilage_area, bone_area)
                   for relation, name, bound, out in (("below", "min_area_mm2", min_area_mm2, scalar.value < min_area_mm2),
                                                      ("above", "max_area_mm2", max_area_mm2, scalar.value > max_area_mm2))
                   if out]
    if thickness < min_mean_thickness_mm:
        implausible.append(f"the mean thickness {thickness:.4g} mm is below min_mean_thickness_mm = "
                           f"{min_mean_thickness_mm:g} mm")
    if thickness > max_mean_thickness_mm:
        implausible.append(f"the mean thickness {thickness:.4g} mm is above max_mean_thickness_mm = "
                           f"{max_mean_thickness_mm:g} mm")
    if implausible:
        raise KernelError(f"not an anatomical result: {'; '.join(implausible)} ({figures})",
                          hint="check the units of the files (--set units=...), that cartilage and bone are two "
                               "different surfaces of one specimen, and the trimming report; for a specimen "
                               "outside these bounds, set them on the mean_thickness step")
    return thickness
