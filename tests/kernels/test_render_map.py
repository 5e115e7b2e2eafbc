import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import Normalize
from matplotlib.image import imread

from cartpipe.context import KernelContext
from cartpipe.errors import KernelError
from cartpipe.kernels._raster import project, rasterize, view_axes
from cartpipe.kernels._geometry import vertex_normals
from cartpipe.kernels.render_map import NO_VALUE_RGB, auto_view, render_map, render_view
from tests.conftest import grid_patch, icosphere_mesh

PARAMS = dict(field="thickness", path="map.png", views=["top"], vmin=None, vmax=None, colormap="viridis",
              unit="mm", size_px=200)


def test_two_triangles_of_a_square_leave_no_pinholes():
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    raster = rasterize(xy, np.zeros(4), np.array([[0, 1, 2], [0, 2, 3]]), (10, 10))
    assert (raster.face >= 0).all()
    assert np.allclose(raster.barycentric.sum(axis=2), 1.0)


def test_the_nearer_surface_wins():
    # Two squares covering the same pixels; the second is nearer (smaller depth).
    xy = np.tile([[0.0, 0.0], [8.0, 0.0], [8.0, 8.0], [0.0, 8.0]], (2, 1))
    depth = np.array([5.0] * 4 + [1.0] * 4)
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    assert (rasterize(xy, depth, faces, (8, 8)).face >= 2).all()
    assert (rasterize(xy, depth[::-1], faces, (8, 8)).face <= 1).all()


def test_chunking_does_not_change_the_image(monkeypatch):
    sphere = icosphere_mesh(subdivisions=3)
    xy, depth, shape = project(sphere.vertices, view_axes((0, 0, 1), (0, 1, 0)), 120)
    whole = rasterize(xy, depth, sphere.faces, shape)
    monkeypatch.setattr("cartpipe.kernels._raster.CHUNK_CANDIDATES", 50)
    chunked = rasterize(xy, depth, sphere.faces, shape)
    assert np.array_equal(whole.face, chunked.face)


def test_top_view_puts_plus_x_right_and_plus_y_up():
    axes = view_axes((0, 0, 1), (0, 1, 0))
    xy, _, (height, width) = project(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), axes, 100)
    assert xy[1, 0] > xy[0, 0] and xy[2, 1] < xy[0, 1]  # rows grow downwards
    assert width > 90 and height > 90


def test_auto_view_looks_at_the_valued_side():
    patch = grid_patch(n=6)
    eye, up = auto_view(patch.vertices, patch.faces, np.ones(patch.n_vertices))
    assert np.allclose(eye, [0, 0, 1]) and abs(up @ eye) < 1e-12


def test_a_gradient_along_x_is_dark_on_the_left_and_bright_on_the_right():
    patch = grid_patch(n=20, size=10.0)
    values = patch.vertices[:, 0] / 10.0
    values[patch.vertices[:, 1] > 9.0] = np.nan  # a top strip without values
    cmap = colormaps["viridis"]
    image = render_view(patch.vertices, patch.faces, values, vertex_normals(patch.vertices, patch.faces),
                        "top", 100, cmap, Normalize(0.0, 1.0))
    middle = image[image.shape[0] // 2]
    covered = np.flatnonzero((middle < 0.99).any(axis=1))
    left, right = middle[covered[1]], middle[covered[-2]]
    assert np.allclose(left, cmap(0.0)[:3], atol=0.05) and np.allclose(right, cmap(1.0)[:3], atol=0.05)
    top_row = image[covered[0] + 2]
    assert np.allclose(top_row[covered[len(covered) // 2]], NO_VALUE_RGB, atol=0.01)


def test_kernel_writes_a_png_and_colours_the_vertices(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    patch = grid_patch(n=10)
    values = patch.vertices[:, 0] / 5.0
    values[0] = np.nan
    mesh = patch.with_fields(vertex={"thickness": values})
    out = render_map(ctx, mesh, **{**PARAMS, "views": ["auto", "top", "front"], "vmin": 0.0, "vmax": 2.0})
    image = imread(tmp_path / "map.png")
    assert image.shape[0] > 150 and image.shape[1] > 3 * 150
    colors = out.vertex_fields["color"]
    assert colors.dtype == np.uint8 and colors.shape == (patch.n_vertices, 4)
    assert np.array_equal(colors[0, :3], np.round(NO_VALUE_RGB * 255).astype(np.uint8))
    highest = np.argmax(values[1:]) + 1
    assert np.array_equal(colors[highest, :3], np.round(np.array(colormaps["viridis"](1.0)[:3]) * 255))
    assert ctx.saved == [tmp_path.joinpath("map.png").relative_to(tmp_path)]
    assert ctx.report["vmin"] == 0.0 and ctx.report["vertices_without_value"] == 1


def test_without_an_output_folder_only_the_colours_are_made(ctx):
    patch = grid_patch(n=3)
    out = render_map(ctx, patch.with_fields(vertex={"thickness": np.ones(patch.n_vertices)}), **PARAMS)
    assert "color" in out.vertex_fields and "png" not in ctx.report


@pytest.mark.parametrize("change, message", [
    ({"views": ["sideways"]}, "unknown view"),
    ({"colormap": "rainbowish"}, "unknown colormap"),
    ({"field": "distance"}, "no vertex field 'distance'"),
])
def test_bad_parameters_are_refused(ctx, change, message):
    patch = grid_patch(n=3)
    with pytest.raises(KernelError, match=message):
        render_map(ctx, patch.with_fields(vertex={"thickness": np.ones(patch.n_vertices)}), **{**PARAMS, **change})
