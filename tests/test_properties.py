"""Property-based tests (hypothesis) of kernel invariants, with bounded example counts for CI."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cartpipe.values import Mesh
from kernels.area import triangle_areas
from kernels.largest_component import largest_component_mask
from kernels.volume import enclosed_volume
from tests.conftest import icosphere_mesh

SETTINGS = settings(max_examples=25, deadline=None)
SPHERE = icosphere_mesh(radius=7.0, subdivisions=2)


@st.composite
def rigid_motions(draw):
    quaternion = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(quaternion) < 1e-3:
        quaternion = np.array([1.0, 0, 0, 0])
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    translation = np.array(draw(st.lists(st.floats(-500, 500), min_size=3, max_size=3)))
    return rotation, translation


@SETTINGS
@given(motion=rigid_motions(), scale=st.floats(0.1, 10))
def test_area_and_volume_are_rigid_invariant_and_scale_as_s2_s3(motion, scale):
    rotation, translation = motion
    moved = SPHERE.vertices @ rotation.T * scale + translation
    base_area = triangle_areas(SPHERE.vertices, SPHERE.faces).sum()
    base_volume = enclosed_volume(SPHERE.vertices, SPHERE.faces)
    assert triangle_areas(moved, SPHERE.faces).sum() == pytest.approx(base_area * scale ** 2, rel=1e-9)
    assert enclosed_volume(moved, SPHERE.faces) == pytest.approx(base_volume * scale ** 3, rel=1e-9)


@SETTINGS
@given(offsets=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100)),
                        min_size=0, max_size=4),
       sizes=st.lists(st.integers(1, 3), min_size=4, max_size=4))
def test_largest_component_is_idempotent(offsets, sizes):
    vertices, faces = [SPHERE.vertices], [SPHERE.faces]
    count = SPHERE.n_vertices
    for (dx, dy, dz), size in zip(offsets, sizes):
        small = icosphere_mesh(radius=0.5, subdivisions=0)
        vertices.append(small.vertices + [dx + 200, dy, dz])
        faces.append(small.faces[: 4 * size] + count)
        count += small.n_vertices
    mesh = Mesh.from_arrays(np.concatenate(vertices), np.concatenate(faces))
    mask, _ = largest_component_mask(mesh.faces, mesh.n_vertices)
    once = mesh.submesh(mask)
    again_mask, n_components = largest_component_mask(once.faces, once.n_vertices)
    assert again_mask.all() and n_components == 1 and once.n_faces == SPHERE.n_faces
