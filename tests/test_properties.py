"""Property-based tests (hypothesis) of kernel invariants, with bounded example counts for CI."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cartpipe.values import Mesh
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.closest_point import FLOAT32_SEARCH_SLACK
from cartpipe.geometry.topology import edge_report
from cartpipe.geometry.contact import OpposingSurface, measure_contact
from cartpipe.geometry.denoise import bilateral_denoise
from cartpipe.geometry.closest_point import closest_points_on_mesh
from cartpipe.geometry.hole_filling import fill_holes
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.components import largest_component_mask
from cartpipe.geometry.enclosed_volume import enclosed_volume
from tests.conftest import grid_patch, icosphere_mesh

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


PATCH = grid_patch(n=16, size=8.0)


def brute_force_distances(points, vertices, faces):
    from cartpipe.geometry.closest_point import closest_point_on_triangles

    a, b, c = (np.repeat(vertices[faces[:, i]][None], len(points), axis=0).reshape(-1, 3) for i in range(3))
    repeated = np.repeat(points, len(faces), axis=0)
    closest, _ = closest_point_on_triangles(repeated, a, b, c)
    return np.linalg.norm(closest - repeated, axis=1).reshape(len(points), len(faces)).min(axis=1)


@SETTINGS
@given(seed=st.integers(0, 2 ** 31), lift=st.floats(0.01, 3.0))
def test_exact_distance_never_exceeds_the_brute_force_minimum(seed, lift):
    rng = np.random.default_rng(seed)
    wavy = PATCH.vertices.copy()
    wavy[:, 2] = 0.4 * np.sin(wavy[:, 0]) * np.cos(wavy[:, 1])
    points = rng.uniform([-1, -1, -lift], [9, 9, lift], size=(40, 3))
    found = closest_points_on_mesh(points, wavy, PATCH.faces, method="exact")
    brute = brute_force_distances(points, wavy, PATCH.faces)
    half_extent = np.ptp(wavy, axis=0).max() / 2
    # The face search runs in float32 (cartpipe.geometry.closest_point._FaceSearch); measured in float64.
    slack = FLOAT32_SEARCH_SLACK * (half_extent + brute)
    assert (found.distance >= brute - 1e-12).all()
    assert (found.distance <= brute + slack).all()


def _patch_with_holes(rng, n_holes):
    keep = np.ones(PATCH.n_faces, dtype=bool)
    face_centres = PATCH.vertices[PATCH.faces].mean(axis=1)[:, :2]
    for centre in rng.uniform(2.0, 6.0, size=(n_holes, 2)):
        keep &= np.linalg.norm(face_centres - centre, axis=1) > rng.uniform(0.4, 0.8)
    return PATCH.submesh(keep)


@SETTINGS
@given(seed=st.integers(0, 2 ** 31), n_holes=st.integers(1, 3), bump=st.floats(-0.5, 0.5))
def test_fill_holes_never_adds_a_loop_and_never_flips_orientation(seed, n_holes, bump):
    mesh = _patch_with_holes(np.random.default_rng(seed), n_holes)
    vertices = mesh.vertices.copy()
    vertices[:, 2] = bump * np.exp(-((vertices[:, 0] - 4) ** 2 + (vertices[:, 1] - 4) ** 2) / 8)
    before = len(boundary_loops(mesh.faces))
    result = fill_holes(vertices, mesh.faces)
    after = len(boundary_loops(result.faces))
    assert after <= before and after >= 1
    report = edge_report(result.faces)
    assert report.nonmanifold_edges == 0 and report.inconsistent_edges == 0
    normals = np.cross(result.vertices[result.faces[:, 1]] - result.vertices[result.faces[:, 0]],
                       result.vertices[result.faces[:, 2]] - result.vertices[result.faces[:, 0]])
    assert (normals[:, 2] > 0).all(), "a patch face points away from the surface's side"


@SETTINGS
@given(seed=st.integers(0, 2 ** 31), sigma_s=st.floats(1e-300, 1e-12))
def test_denoise_with_vanishing_sigma_s_moves_nothing(seed, sigma_s):
    rng = np.random.default_rng(seed)
    noisy = PATCH.vertices + np.c_[np.zeros((PATCH.n_vertices, 2)), rng.normal(0, 0.02, PATCH.n_vertices)]
    moved = bilateral_denoise(noisy, PATCH.faces, sigma_c=0.5, sigma_s=sigma_s, iterations=3)
    np.testing.assert_allclose(moved, noisy, rtol=0, atol=1e-9)


@SETTINGS
@given(depth=st.floats(-0.3, 0.3), eps=st.lists(st.floats(0.001, 1.5), min_size=4, max_size=4))
def test_contact_area_is_monotone_in_eps1_and_eps2(depth, eps):
    # A dome pressed into a flat B by `depth` (negative: a gap): more tolerance never means less contact.
    dome = PATCH.vertices.copy()
    dome[:, 2] = depth - 0.05 * ((dome[:, 0] - 4) ** 2 + (dome[:, 1] - 4) ** 2)
    flat_b = grid_patch(n=20, size=12.0)
    b_vertices = flat_b.vertices - [2.0, 2.0, 0.0]
    surface_b = OpposingSurface(b_vertices, flat_b.faces[:, ::-1])  # B's normals face down, towards A
    eps1_low, eps1_high = sorted(eps[:2])
    eps2_low, eps2_high = sorted(eps[2:])

    def area(eps1, eps2):
        return measure_contact(dome, PATCH.faces, surface_b, eps1=eps1, eps2=eps2).region.area

    base = area(eps1_low, eps2_low)
    if depth > 0.01:
        assert base > 0, "the pressed-in dome must be in contact"
    assert area(eps1_high, eps2_low) >= base - 1e-9
    assert area(eps1_low, eps2_high) >= base - 1e-9
