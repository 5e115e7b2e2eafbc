import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.stack import Stack
from cartpipe.values import Scalar
from cartpipe.kernels.mean_thickness import mean_thickness
from cartpipe.geometry.mean_thickness import mean_thickness_2v


def shell(radius, thickness):
    """Volume and areas of concentric spheres (inner radius, wall thickness)."""
    outer = radius + thickness
    return 4 / 3 * np.pi * (outer ** 3 - radius ** 3), 4 * np.pi * outer ** 2, 4 * np.pi * radius ** 2


def test_slab_is_exact():
    assert mean_thickness_2v(2.5 * 40.0, 40.0, 40.0) == pytest.approx(2.5, rel=1e-15)


@pytest.mark.parametrize("radius", [5.0, 20.0, 80.0])
def test_concentric_spheres_err_by_d_squared_over_r_squared(radius):
    d = 2.0
    estimate = mean_thickness_2v(*shell(radius, d))
    # Exactly d (R^2 + R d + d^2 / 3) / (R^2 + R d + d^2 / 2): below d by about d^3 / (6 R^2).
    assert estimate < d
    assert d - estimate == pytest.approx(d * (d ** 2 / 6) / (radius ** 2 + radius * d + d ** 2 / 2), rel=1e-12)


def test_kernel_reads_the_scalars_by_name_and_leaves_them_on_the_stack(ctx):
    volume, outer, inner = shell(20.0, 2.0)
    stack = Stack()
    for scalar in (Scalar("cartilage_area", outer, "mm^2"), Scalar("volume", volume, "mm^3"),
                   Scalar("bone_area", inner, "mm^2"), Scalar("faces_trimmed_d0", 3, "count")):
        stack.push(scalar)
    spec = mean_thickness.kernel_spec
    thickness = mean_thickness(ctx, *stack.take(spec))
    assert thickness == pytest.approx(mean_thickness_2v(volume, outer, inner))
    assert [s.name for s in stack.scalars] == ["cartilage_area", "volume", "bone_area", "faces_trimmed_d0"]
    assert spec.pushes[0].unit == "mm"


def test_wrong_unit_is_refused(ctx):
    with pytest.raises(KernelError, match="volume is in mm\\^2"):
        mean_thickness(ctx, Scalar("volume", 10.0, "mm^2"), Scalar("cartilage_area", 1.0, "mm^2"),
                       Scalar("bone_area", 1.0, "mm^2"))


def test_empty_surfaces_are_refused(ctx):
    with pytest.raises(KernelError, match="areas must be positive"):
        mean_thickness(ctx, Scalar("volume", 0.0, "mm^3"), Scalar("cartilage_area", 0.0, "mm^2"),
                       Scalar("bone_area", 0.0, "mm^2"))


@pytest.mark.parametrize("volume, area, words", [
    (1.5e-6, 1.03e-3, ["cartilage_area 0.00103 mm^2 is below min_area_mm2 = 1 mm^2",
                       "the mean thickness 0.001456 mm is below min_mean_thickness_mm = 0.01 mm"]),
    (3e-13, 1032.0, ["the mean thickness 2.907e-16 mm is below min_mean_thickness_mm"]),
    (40000.0, 1000.0, ["the mean thickness 40 mm is above max_mean_thickness_mm = 10 mm"]),
    (1e6, 1e5, ["cartilage_area 1e+05 mm^2 is above max_area_mm2 = 50000 mm^2"]),
])
def test_results_outside_anatomical_sizes_stop_with_the_figures(ctx, volume, area, words):
    scalars = (Scalar("volume", volume, "mm^3"), Scalar("cartilage_area", area, "mm^2"),
               Scalar("bone_area", area, "mm^2"))
    with pytest.raises(KernelError, match="not an anatomical result") as refused:
        mean_thickness(ctx, *scalars)
    message = str(refused.value)
    assert all(w in message for w in words), message
    assert f"V = {volume:.4g} mm^3" in message and "set them on the mean_thickness step" in message


def test_the_anatomical_bounds_are_declared_params(ctx):
    scalars = (Scalar("volume", 3e-3, "mm^3"), Scalar("cartilage_area", 0.5, "mm^2"), Scalar("bone_area", 0.5, "mm^2"))
    # a specimen outside the human bounds (0.5 mm^2, 3 um thick) passes once they are lowered
    assert mean_thickness(ctx, *scalars, min_area_mm2=0.1, min_mean_thickness_mm=1e-3) == pytest.approx(0.006)
