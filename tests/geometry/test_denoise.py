"""Tests of cartpipe.geometry.denoise: the bilateral filter and the shape change it causes."""

import math

import numpy as np
import pytest

from cartpipe.geometry.denoise import bilateral_denoise, neighbour_pairs, shape_change
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.topology import boundary_vertex_mask as border_vertex_mask
from cartpipe.geometry.vertex_geometry import vertex_areas, vertex_normals
from tests.conftest import grid_patch, icosphere_mesh


@pytest.mark.parametrize("sigma_s", [1e-12, 1e-300])
def test_vanishing_similarity_scale_moves_nothing(sigma_s):
    noisy = icosphere_mesh(subdivisions=3)
    rng = np.random.default_rng(5)
    vertices = noisy.vertices + rng.normal(0, 0.05, noisy.vertices.shape)
    moved = bilateral_denoise(vertices, noisy.faces, sigma_c=1.0, sigma_s=sigma_s, iterations=3)
    assert np.array_equal(moved, vertices)


def test_a_crease_much_higher_than_sigma_s_is_kept():
    # A roof: two planes meeting at 90 degrees along y = 0.
    patch = grid_patch(n=20, size=4.0)
    vertices = patch.vertices - [2.0, 2.0, 0.0]
    vertices[:, 2] = -np.abs(vertices[:, 0])
    ridge = np.abs(vertices[:, 0]) < 1e-9
    fixed = border_vertex_mask(patch.faces, patch.n_vertices)
    bilateral = bilateral_denoise(vertices, patch.faces, sigma_c=0.2, sigma_s=0.03, iterations=5, fixed=fixed)
    wide = bilateral_denoise(vertices, patch.faces, sigma_c=0.2, sigma_s=10.0, iterations=5, fixed=fixed)
    ridge_drop = np.abs(bilateral[ridge & ~fixed, 2]).max()
    assert ridge_drop < 0.01 < np.abs(wide[ridge & ~fixed, 2]).max()


def test_shape_change_of_an_open_surface_is_the_swept_volume():
    patch = grid_patch(n=6, size=6.0)
    lifted = patch.vertices.copy()
    interior = ~border_vertex_mask(patch.faces, patch.n_vertices)
    lifted[interior, 2] += 0.5
    change = shape_change(patch.vertices, lifted, patch.faces, closed=False)
    # The volume between the plates: the flat one reversed and the lifted one form a closed surface.
    both = np.vstack([patch.vertices, lifted])
    closed = np.vstack([patch.faces[:, ::-1], patch.faces + patch.n_vertices])
    assert change.swept_volume == pytest.approx(enclosed_volume(both, closed), rel=1e-12)
    # A plateau of height 0.5 over the 4 x 4 interior square, with a one-cell ramp around it.
    assert 0.5 * 16 < change.swept_volume < 0.5 * 36
    assert math.isnan(change.volume_change_percent) and change.area_change_percent > 0


def test_volume_preservation_leaves_no_net_swept_volume():
    sphere = icosphere_mesh(radius=10.0, subdivisions=4)
    cap = sphere.submesh(sphere.to_trimesh().triangles_center[:, 2] > 5.0)
    rng = np.random.default_rng(8)
    noisy = cap.vertices + rng.normal(0, 0.02, cap.vertices.shape)
    fixed = border_vertex_mask(cap.faces, cap.n_vertices)
    kept = bilateral_denoise(noisy, cap.faces, sigma_c=0.5, sigma_s=0.05, iterations=3, fixed=fixed)
    plain = bilateral_denoise(noisy, cap.faces, sigma_c=0.5, sigma_s=0.05, iterations=3, fixed=fixed,
                              preserve_volume=False)
    area = vertex_areas(noisy, cap.faces).sum()
    assert shape_change(noisy, plain, cap.faces, closed=False).swept_volume < -1e-3 * area
    assert abs(shape_change(noisy, kept, cap.faces, closed=False).swept_volume) < 1e-4 * area


def test_vertex_normals_point_out_of_a_sphere():
    sphere = icosphere_mesh(subdivisions=3)
    normals = vertex_normals(sphere.vertices, sphere.faces)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.999


def test_one_pass_matches_the_formula_written_out_pair_by_pair():
    # Fleishman's update at one vertex, from the definition (float64, no vectorization).
    patch = grid_patch(n=6, size=2.0)
    rng = np.random.default_rng(9)
    vertices = patch.vertices + np.outer(rng.normal(0, 0.03, patch.n_vertices), [0, 0, 1])
    sigma_c, sigma_s = 0.5, 0.05
    moved = bilateral_denoise(vertices, patch.faces, sigma_c=sigma_c, sigma_s=sigma_s, iterations=1,
                              preserve_volume=False)
    normals = vertex_normals(vertices, patch.faces)
    for v in (14, 21):
        num = den = 0.0
        for q in range(len(vertices)):
            offset = vertices[q] - vertices[v]
            if q == v or offset @ offset >= (2 * sigma_c) ** 2:
                continue
            h = offset @ normals[v]
            t2 = offset @ offset - h * h
            w = math.exp(-t2 / (2 * sigma_c**2)) * math.exp(-h * h / (2 * sigma_s**2))
            num, den = num + w * h, den + w
        expected = vertices[v] + normals[v] * num / (1.0 + den)
        assert np.allclose(moved[v], expected, atol=1e-6)


def test_neighbour_pairs_are_the_ball():
    points = np.random.default_rng(1).uniform(0, 1, (200, 3))
    pairs = neighbour_pairs(points, 0.2)
    distance = np.linalg.norm(points[:, None] - points[None], axis=2)
    i, j = np.nonzero(np.triu(distance < 0.2, k=1))
    assert sorted(map(tuple, pairs.tolist())) == sorted(zip(i.tolist(), j.tolist()))


def test_a_pass_in_blocks_on_two_threads_is_the_pass_on_one(monkeypatch):
    import contextlib

    import cartpipe.geometry.denoise as denoise

    sphere = icosphere_mesh(radius=10.0, subdivisions=4)
    noisy = sphere.vertices + np.random.default_rng(3).normal(0, 0.05, sphere.vertices.shape)
    one_block = bilateral_denoise(noisy, sphere.faces, sigma_c=0.8, sigma_s=0.05, iterations=2)
    monkeypatch.setattr(denoise._MeanHeights, "BLOCK", 1000)  # many blocks, two threads
    threaded = bilateral_denoise(noisy, sphere.faces, sigma_c=0.8, sigma_s=0.05, iterations=2)
    monkeypatch.setattr(denoise, "_second_thread", lambda: contextlib.nullcontext(None))
    single = bilateral_denoise(noisy, sphere.faces, sigma_c=0.8, sigma_s=0.05, iterations=2)
    assert np.array_equal(threaded, single) and np.array_equal(threaded, one_block)
    assert not np.array_equal(threaded, noisy)


def test_shape_change_from_given_face_normals_is_the_enclosed_volume_change():
    from cartpipe.geometry.areas import triangle_normals

    sphere = icosphere_mesh(radius=10.0, subdivisions=3)
    moved = sphere.vertices * 1.01 + [0.5, 0.0, 0.0]
    given = shape_change(sphere.vertices, moved, sphere.faces, closed=True,
                         normals_before=triangle_normals(sphere.vertices, sphere.faces),
                         normals_after=triangle_normals(moved, sphere.faces))
    v0, v1 = enclosed_volume(sphere.vertices, sphere.faces), enclosed_volume(moved, sphere.faces)
    assert given.swept_volume == pytest.approx(v1 - v0, rel=1e-12)
    assert given.volume_change_percent == pytest.approx(100 * (1.01**3 - 1), rel=1e-9)
    assert given.area_change_percent == pytest.approx(100 * (1.01**2 - 1), rel=1e-9)
    assert given == shape_change(sphere.vertices, moved, sphere.faces, closed=True)


def test_a_surface_far_from_the_origin_is_denoised_as_at_it():
    # A CT hip sits ~850 mm from the scanner's origin: taken in float32 from there, the pass read the
    # Lenhart tibia's bone 3.8e-5 mm off (0.5 % of its displacement) after a translation by 1000 mm.
    rng = np.random.default_rng(3)
    patch = grid_patch(n=30, size=6.0)
    vertices = patch.vertices + rng.normal(0.0, 0.02, patch.vertices.shape)
    shift = np.array([1000.0, -800.0, 900.0])
    kwargs = dict(sigma_c=0.3, sigma_s=0.05, iterations=3)
    near = bilateral_denoise(vertices, patch.faces, **kwargs)
    far = bilateral_denoise(vertices + shift, patch.faces, **kwargs) - shift
    assert np.abs(near - vertices).max() > 1e-3  # it does move the vertices
    assert np.abs(far - near).max() < 1e-9
