"""The field map's pictures: the z-buffer, the cameras, the shaded colours and the colour tables."""

import numpy as np
import pytest
from matplotlib import colormaps

from cartpipe.geometry.raster.colormaps import NAMES, lookup_table
from cartpipe.geometry.raster.zbuffer import project, rasterize, view_axes
from cartpipe.geometry.vertex_geometry import vertex_normals
from cartpipe.geometry.raster.field_map import NO_VALUE_RGB, auto_view, render_view
from tests.conftest import grid_patch, icosphere_mesh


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
    monkeypatch.setattr("cartpipe.geometry.raster.zbuffer.CHUNK_CANDIDATES", 50)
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
    image, pixels_per_mm = render_view(patch.vertices, patch.faces, values,
                                       vertex_normals(patch.vertices, patch.faces), "top", 100,
                                       lookup_table("viridis"), 0.0, 1.0)
    assert image.dtype == np.uint8 and pixels_per_mm == pytest.approx(100 * 0.92 / 10.0)
    middle = image[image.shape[0] // 2] / 255.0
    covered = np.flatnonzero((middle < 0.99).any(axis=1))
    left, right = middle[covered[1]], middle[covered[-2]]
    assert np.allclose(left, cmap(0.0)[:3], atol=0.05) and np.allclose(right, cmap(1.0)[:3], atol=0.05)
    top_row = image[covered[0] + 2]
    assert np.allclose(top_row[covered[len(covered) // 2]], NO_VALUE_RGB, atol=2)


@pytest.mark.parametrize("name", NAMES)
def test_the_built_in_colour_tables_are_matplotlibs(name):
    expected = np.round(np.asarray(colormaps[name](np.arange(256)))[:, :3] * 255)
    np.testing.assert_array_equal(lookup_table(name), expected)
    np.testing.assert_array_equal(lookup_table(name + "_r"), expected[::-1])


def test_a_colormap_not_built_in_comes_from_matplotlib():
    expected = np.round(np.asarray(colormaps["twilight"].resampled(256)(np.arange(256)))[:, :3] * 255)
    np.testing.assert_array_equal(lookup_table("twilight"), expected)
    assert lookup_table("rainbowish") is None


def test_render_views_with_the_meshs_face_normals_draws_the_same_image():
    from cartpipe.geometry.raster.field_map import render_views

    sphere = icosphere_mesh(subdivisions=3)
    values = sphere.vertices[:, 2].copy()
    values[values < -0.5] = np.nan  # part without values: auto looks at the valued side
    table = lookup_table("viridis")
    own, own_scale = render_views(sphere.vertices, sphere.faces, values, ["auto", "top"], 90, table, -1.0, 1.0)
    given, given_scale = render_views(sphere.vertices, sphere.faces, values, ["auto", "top"], 90, table, -1.0, 1.0,
                                      face_normals=sphere.face_normal_vectors)
    assert own_scale == given_scale
    assert all(np.array_equal(a, b) for a, b in zip(own, given))
    assert auto_view(sphere.vertices, sphere.faces, values)[0].tolist() == \
        auto_view(sphere.vertices, sphere.faces, values, sphere.face_normal_vectors)[0].tolist()
