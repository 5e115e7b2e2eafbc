import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cartpipe.errors import KernelError
from cartpipe.values import Mesh, Scalar
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.vertex_geometry import vertex_areas
from cartpipe.stats.field_statistics import STAT_NAMES, field_statistics, weighted_percentiles
from cartpipe.kernels.thickness_stats import thickness_stats
from tests.conftest import grid_patch, icosphere_mesh


def test_vertex_areas_sum_to_the_mesh_area():
    sphere = icosphere_mesh(subdivisions=2)
    areas = vertex_areas(sphere.vertices, sphere.faces)
    assert areas.sum() == pytest.approx(triangle_areas(sphere.vertices, sphere.faces).sum(), rel=1e-12)
    assert (areas > 0).all()


def test_statistics_by_hand_with_nan_excluded():
    values = np.array([1.0, 2.0, 3.0, 6.0, np.nan, np.nan])
    stats = field_statistics(values, np.ones(6), weighting="vertex")
    assert stats["n_valid"] == 4 and stats["n_nan"] == 2
    assert stats["valid_fraction"] == pytest.approx(100 * 4 / 6)
    assert stats["mean"] == 3.0 and stats["min"] == 1.0 and stats["max"] == 6.0
    assert stats["sd"] == pytest.approx(np.sqrt(14 / 4))
    assert stats["cov"] == pytest.approx(100 * np.sqrt(14 / 4) / 3)
    assert stats["median"] == 2.5


def test_area_weighting_ignores_how_densely_each_half_is_meshed():
    # Left half meshed 4x finer than the right: a field of 1 on the left and 3 on the right.
    fine, coarse = grid_patch(n=16, size=4.0), grid_patch(n=4, size=4.0)
    vertices = np.vstack([fine.vertices, coarse.vertices + [4.0, 0, 0]])
    faces = np.vstack([fine.faces, coarse.faces + fine.n_vertices])
    values = np.where(vertices[:, 0] < 4.0 - 1e-9, 1.0, 3.0)
    values[(vertices[:, 0] > 4.0 - 1e-9) & (vertices[:, 0] < 4.0 + 1e-9)] = np.nan  # the seam
    area = field_statistics(values, vertex_areas(vertices, faces), weighting="area")
    nodes = field_statistics(values, vertex_areas(vertices, faces), weighting="vertex")
    assert area["area_weighted_mean"] == pytest.approx(2.0, abs=0.06)
    share_of_threes = np.mean(values[np.isfinite(values)] == 3.0)
    assert nodes["mean"] == area["mean"] == pytest.approx(1 + 2 * share_of_threes)
    assert area["cov"] == pytest.approx(50.0, rel=0.05)
    node_sd = 2 * np.sqrt(share_of_threes * (1 - share_of_threes))
    assert nodes["cov"] == pytest.approx(100 * node_sd / (1 + 2 * share_of_threes))


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.integers(1, 40), elements=st.floats(-100, 100)), st.floats(0, 100))
def test_equal_weights_give_the_hazen_percentile(values, percentile):
    got = weighted_percentiles(values, np.ones(len(values)), [percentile])[0]
    assert got == pytest.approx(np.percentile(values, percentile, method="hazen"), abs=1e-9)


def test_kernel_pushes_every_statistic_in_order(ctx):
    patch = grid_patch(n=4)
    values = patch.vertices[:, 0] / 10.0
    mesh = patch.with_fields(vertex={"thickness": values})
    pushed = thickness_stats(ctx, mesh, field="thickness", weighting="area")
    assert len(pushed) == len(STAT_NAMES) == len(thickness_stats.kernel_spec.pushes)
    named = dict(zip(STAT_NAMES, pushed))
    assert named["min"] == 0.0 and named["max"] == 1.0 and named["valid_fraction"] == 100.0
    assert named["area_weighted_mean"] == pytest.approx(0.5)
    assert [o.name for o in thickness_stats.kernel_spec.pushes] == [f"thickness_{n}" for n in STAT_NAMES]


def test_regions_get_their_own_statistics(ctx):
    patch = grid_patch(n=4)
    centroid_x = patch.vertices[patch.faces].mean(axis=1)[:, 0]
    region = np.where(centroid_x < 5.0, "medial", "lateral")
    values = np.where(patch.vertices[:, 0] <= 5.0, 1.0, 2.0)
    mesh = patch.with_fields(vertex={"thickness": values}, face={"region": region})
    thickness_stats(ctx, mesh, field="thickness", weighting="area")
    regions = ctx.report["regions"]
    assert set(regions) == {"medial", "lateral"}
    assert regions["medial"]["max"] == 1.0 and regions["lateral"]["min"] == 1.0  # the seam counts in both
    assert regions["lateral"]["max"] == 2.0


def test_all_nan_field_warns_and_gives_nan(ctx):
    patch = grid_patch(n=2)
    mesh = patch.with_fields(vertex={"thickness": np.full(patch.n_vertices, np.nan)})
    pushed = thickness_stats(ctx, mesh, field="thickness", weighting="area")
    named = dict(zip(STAT_NAMES, pushed))
    assert np.isnan(named["mean"]) and named["valid_fraction"] == 0.0
    assert ctx.warnings and "no valid value" in ctx.warnings[0]


def test_missing_field_is_refused(ctx):
    with pytest.raises(KernelError, match="no vertex field 'distance'"):
        thickness_stats(ctx, grid_patch(n=2), field="distance", weighting="area")


def test_cov_of_a_mean_near_zero_is_null_not_a_number():
    # Values of a few micrometres (two surfaces on top of each other): sd / mean would be a huge "CoV".
    values = np.array([0.0, 2e-6, 1e-6, 0.0, 5e-4])
    stats = field_statistics(values, np.ones(len(values)))
    assert np.isnan(stats["cov"]) and stats["mean"] == pytest.approx(values.mean())
    assert Scalar("thickness_cov", stats["cov"], "%").as_json()["value"] is None  # null in results.json


def test_a_plain_mean_that_follows_the_meshing_is_warned_about(ctx):
    """A decimated tibia bone (dense at the rim) read thickness_mean 1.338 mm against 1.572, area-weighted 1.578,
    with no word: the kernel now says which mean is the surface's."""
    fine, coarse = grid_patch(n=16, size=4.0), grid_patch(n=4, size=4.0)
    vertices = np.vstack([fine.vertices, coarse.vertices + [5.0, 0, 0]])
    faces = np.vstack([fine.faces, coarse.faces + fine.n_vertices])
    values = np.where(vertices[:, 0] < 4.5, 1.0, 3.0)
    uneven = Mesh.from_arrays(vertices, faces, label="bone").with_fields(vertex={"thickness": values})
    pushed = dict(zip(STAT_NAMES, thickness_stats(ctx, uneven, field="thickness", weighting="area")))
    assert pushed["area_weighted_mean"] == pytest.approx(2.0) and pushed["mean"] < 1.2
    assert any("report thickness_area_weighted_mean" in w for w in ctx.warnings)
    ctx.warnings.clear()
    even = grid_patch(n=8).with_fields(vertex={"thickness": 1.0 + grid_patch(n=8).vertices[:, 0] / 10.0})
    thickness_stats(ctx, even, field="thickness", weighting="area")
    assert not ctx.warnings
