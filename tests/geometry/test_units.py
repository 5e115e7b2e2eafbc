"""units: the extent a mesh's units are judged on, and the scale factors to mm."""

import numpy as np
import pytest

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.boundary import edge_connected_face_labels
from cartpipe.geometry.units import SCALE_TO_MM, measured_extent, span
from tests.conftest import grid_patch, icosphere_mesh


def test_the_extent_is_that_of_the_largest_piece_not_of_a_far_speck():
    patch = grid_patch(n=10, size=40.0)
    speck = np.array([[1000.0, 0, 0], [1000.5, 0, 0], [1000, 0.5, 0]])
    vertices = np.vstack([patch.vertices, speck])
    faces = np.vstack([patch.faces, [[len(patch.vertices), len(patch.vertices) + 1, len(patch.vertices) + 2]]])
    assert measured_extent(vertices, faces) == pytest.approx(40.0)
    assert span(vertices, faces) == pytest.approx(1000.5)


def test_an_unmerged_export_is_judged_on_its_full_size():
    sphere = icosphere_mesh(radius=20.0, subdivisions=2)
    corners = sphere.vertices[sphere.faces].reshape(-1, 3)  # every triangle a piece of its own
    faces = np.arange(len(corners)).reshape(-1, 3)
    assert measured_extent(corners, faces) > 30.0


def test_given_labels_and_areas_change_nothing():
    sphere = icosphere_mesh(radius=20.0, subdivisions=2)
    assert measured_extent(sphere.vertices, sphere.faces) == measured_extent(
        sphere.vertices, sphere.faces, edge_connected_face_labels(sphere.faces),
        triangle_areas(sphere.vertices, sphere.faces))


def test_scale_factors():
    assert SCALE_TO_MM == {"mm": 1.0, "cm": 10.0, "in": 25.4, "m": 1000.0}
