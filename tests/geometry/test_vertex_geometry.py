"""vertex_geometry: vertex normals, barycentric vertex areas and the mean edge length."""

import numpy as np
import pytest

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.vertex_geometry import mean_edge_length, vertex_areas, vertex_normals
from tests.conftest import grid_patch, icosphere_mesh


def test_sphere_normals_point_outward_and_vertex_areas_sum_to_the_area():
    sphere = icosphere_mesh(radius=10.0, subdivisions=3)
    normals = vertex_normals(sphere.vertices, sphere.faces)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1)[:, None]
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.999
    areas = vertex_areas(sphere.vertices, sphere.faces)
    assert areas.sum() == pytest.approx(triangle_areas(sphere.vertices, sphere.faces).sum())


def test_an_unused_vertex_has_no_normal_and_no_area():
    patch = grid_patch(n=2)
    vertices = np.vstack([patch.vertices, [[50.0, 50.0, 50.0]]])
    assert not vertex_normals(vertices, patch.faces)[-1].any() and vertex_areas(vertices, patch.faces)[-1] == 0


def test_mean_edge_length_of_a_grid():
    # Per face: two sides of 1 and a diagonal of sqrt 2.
    patch = grid_patch(n=4, size=4.0)
    assert mean_edge_length(patch.vertices, patch.faces) == pytest.approx((2 + np.sqrt(2)) / 3)
