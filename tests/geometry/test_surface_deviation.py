"""The deviation of a scan from another scan of the same surface: along the normals, or to the closest point."""

import numpy as np
import pytest

from cartpipe.geometry.surface_deviation import surface_deviation
from tests.conftest import grid_patch


def _flat(n=20, size=10.0, z=0.0):
    patch = grid_patch(n=n, size=size, z=z)
    return patch.vertices, patch.faces


@pytest.mark.parametrize("method", ["ray", "closest"])
def test_surface_deviation_between_parallel_patches(method):
    vertices, faces = _flat()
    inner = (vertices[:, 0] > 1) & (vertices[:, 0] < 9) & (vertices[:, 1] > 1) & (vertices[:, 1] < 9)
    for offset in (0.07, -0.07):
        target = vertices + [0.013, 0.029, offset]  # shifted so the tips fall inside triangles
        found = surface_deviation(vertices, faces, target, faces, method=method, max_distance=0.5)
        assert np.allclose(found.distance[inner], offset, atol=1e-9)
        assert np.allclose(found.vector[inner], [0, 0, offset], atol=1e-9)
        assert np.all((found.corner_weight_square[inner] > 1 / 3 - 1e-9) & (found.corner_weight_square[inner] < 1))
    far = surface_deviation(vertices, faces, vertices + [0.013, 0.029, 0.7], faces, method=method, max_distance=0.5)
    assert not far.valid.any() and far.excluded_far > 0
    assert far.excluded_far + far.excluded_rim == len(vertices)


def test_surface_deviation_corner_weights_are_1_on_target_vertices_and_a_third_at_centroids():
    vertices, faces = _flat()
    on_vertices = surface_deviation(vertices, faces, vertices + [0, 0, 0.05], faces, method="closest")
    # Tips on the target's rim vertices count as non-overlap; the 19 x 19 interior ones remain.
    assert np.count_nonzero(on_vertices.valid) == 19 * 19
    assert np.allclose(on_vertices.corner_weight_square[on_vertices.valid], 1.0)
    centroids = vertices[faces].mean(axis=1)
    points = np.concatenate([vertices, centroids])
    source_faces = np.concatenate([faces, len(vertices) + np.arange(len(centroids))[:, None].repeat(3, 1)])
    at_centroids = surface_deviation(points, source_faces, vertices + [0, 0, 0.05], faces, method="closest")
    assert np.allclose(at_centroids.corner_weight_square[len(vertices):], 1 / 3)


def test_closest_deviation_leaves_out_vertices_past_the_target_rim():
    vertices, faces = _flat(n=20, size=10.0)
    target_vertices, target_faces = _flat(n=10, size=5.0)
    shift = np.array([0.013, 0.029, 0.05])
    target_vertices = target_vertices + shift
    inside = np.all((vertices[:, :2] > shift[:2]) & (vertices[:, :2] < 5 + shift[:2]), axis=1)
    found = surface_deviation(vertices, faces, target_vertices, target_faces, method="closest")
    assert np.array_equal(found.valid, inside)
    assert found.excluded_rim == np.count_nonzero(~inside) and found.excluded_far == 0
    ray = surface_deviation(vertices, faces, target_vertices, target_faces, method="ray")
    assert np.array_equal(ray.valid, inside) and ray.excluded_far == np.count_nonzero(~inside)


def test_surface_deviation_rejects_unknown_methods():
    vertices, faces = _flat(n=2)
    with pytest.raises(ValueError):
        surface_deviation(vertices, faces, vertices, faces, method="normal")


def test_closest_deviation_is_signed_by_the_pseudo_normal_at_a_sharp_rim(real_data):
    # The libhip m3 femoral cartilage against itself moved by half a degree (about a point 0.06 mm
    # off): beside its thin rim the closest point lies on an edge or corner, where the closest face's
    # own normal gave the wrong side at 27 of its 5992 vertices (up to 0.16 mm). The sign must be the
    # winding number's: negative outside the reference (its surface lies behind the vertex), positive inside.
    import igl

    from cartpipe.meshio import read_mesh

    vertices, faces = read_mesh(real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_w_gap.stl")[:2]
    matrix = np.array([[0.999980961532, 1.90384679143e-05, 0.00617059242717, 5.19752137855],
                       [1.90384679143e-05, 0.999980961532, -0.00617059242717, -5.17752137855],
                       [-0.00617059242717, 0.00617059242717, 0.999961923064, 0.307341601175]])
    moved = vertices @ matrix[:, :3].T + matrix[:, 3]
    found = surface_deviation(moved, faces, vertices, faces, method="closest", max_distance=1.0)
    inside = igl.winding_number(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), moved) > 0.5
    valid = np.isfinite(found.distance) & (np.abs(found.distance) > 1e-9)
    assert valid.sum() > 0.99 * len(moved)
    assert np.array_equal(found.distance[valid] > 0, inside[valid])
