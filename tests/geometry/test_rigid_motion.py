"""rigid_motion: how rigid a homogeneous matrix is, its rotation angle, and moving a mesh by it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.rigid_motion import RIGID_TOLERANCE, apply_transform, rigidity_error, rotation_angle_deg
from tests.conftest import icosphere_mesh


def test_a_rotation_printed_with_six_decimals_is_rigid_and_a_tiny_scale_is_not():
    rotation = Rotation.from_euler("xyz", [17, -31, 64], degrees=True).as_matrix()
    assert rigidity_error(rotation) < 1e-12
    assert rigidity_error(rotation.round(6)) <= RIGID_TOLERANCE
    assert rigidity_error(1.0001 * rotation) > RIGID_TOLERANCE


@pytest.mark.parametrize("degrees", [0.0, 12.5, 90.0, 179.0])
def test_the_rotation_angle_is_the_angle_about_the_axis(degrees):
    rotation = Rotation.from_rotvec(np.radians(degrees) * np.array([1.0, 2.0, -2.0]) / 3.0).as_matrix()
    assert rotation_angle_deg(rotation) == pytest.approx(degrees, abs=1e-6)


def test_a_mirror_reverses_the_winding_so_normals_stay_outward():
    sphere = icosphere_mesh(radius=5.0, subdivisions=2)
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    mirror[:3, 3] = [1.0, 2.0, 3.0]
    vertices, faces = apply_transform(sphere.vertices, sphere.faces, mirror)
    assert np.allclose(vertices, sphere.vertices * [-1, 1, 1] + [1, 2, 3])
    outward = np.einsum("ij,ij->i", triangle_normals(vertices, faces), vertices[faces].mean(axis=1) - [1, 2, 3])
    assert (outward > 0).all()


def test_a_rotation_keeps_the_winding():
    sphere = icosphere_mesh(radius=5.0, subdivisions=1)
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    vertices, faces = apply_transform(sphere.vertices, sphere.faces, matrix)
    assert faces is sphere.faces and np.allclose(np.linalg.norm(vertices, axis=1), 5.0)
