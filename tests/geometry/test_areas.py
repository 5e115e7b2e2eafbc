"""Triangle normals and areas, and the vector area of a surface and of its border."""

import numpy as np
import pytest

from cartpipe.geometry.areas import loop_vector_area, triangle_areas, triangle_normals, vector_area
from tests.conftest import grid_patch, icosphere_mesh


def test_triangle_areas_of_a_unit_square():
    assert triangle_areas(grid_patch(n=1, size=1.0).vertices, grid_patch(n=1, size=1.0).faces).tolist() == [0.5, 0.5]


def test_triangle_normals_are_the_cross_products_of_the_edges():
    sphere = icosphere_mesh(subdivisions=2)
    a, b, c = (sphere.vertices[sphere.faces[:, i]] for i in range(3))
    np.testing.assert_array_equal(triangle_normals(sphere.vertices, sphere.faces), np.cross(b - a, c - a))


def test_a_closed_surface_has_no_vector_area_and_a_patch_has_its_border_s():
    sphere = icosphere_mesh(subdivisions=2)
    assert np.abs(vector_area(sphere.vertices, sphere.faces)).max() < 1e-9
    patch = grid_patch(n=4, size=2.0)
    border = [(i, 0) for i in range(5)] + [(4, j) for j in range(1, 5)] + [(i, 4) for i in range(3, -1, -1)] \
        + [(0, j) for j in range(3, 0, -1)]
    loop = patch.vertices[[5 * i + j for i, j in border]]
    np.testing.assert_allclose(vector_area(patch.vertices, patch.faces), loop_vector_area(loop), atol=1e-12)
    assert vector_area(patch.vertices, patch.faces)[2] == pytest.approx(4.0)
