import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.stack import Stack
from cartpipe.values import Scalar
from cartpipe.kernels.mean_thickness import mean_thickness, mean_thickness_2v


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
