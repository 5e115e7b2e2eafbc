"""repair_mesh: MeshLab's clean-up keeps the input's majority orientation."""

import numpy as np

from cartpipe.geometry.mesh_repair import repair_mesh
from tests.conftest import grid_patch


def test_repair_keeps_the_majority_orientation_of_an_open_patch():
    patch = grid_patch(n=8)
    faces = patch.faces.copy()
    faces[:10] = faces[:10, ::-1]
    vertices, repaired = repair_mesh(patch.vertices, faces)
    normals = np.cross(vertices[repaired[:, 1]] - vertices[repaired[:, 0]], vertices[repaired[:, 2]] - vertices[repaired[:, 0]])
    assert (normals[:, 2] > 0).all()
