"""cartpipe.geometry.trimming.surface: the facts refreshed after a removal are those of a brute-force search."""

import numpy as np

from cartpipe.geometry.closest_point import closest_point_on_triangles, closest_points_on_mesh
from cartpipe.geometry.trimming.result import Correspondence
from cartpipe.geometry.trimming.surface import TrimmedSurface, refresh
from tests.conftest import grid_patch


def wavy(n, size, z, phase, label):
    mesh = grid_patch(n=n, size=size, z=z, label=label)
    v = np.array(mesh.vertices)
    v[:, 2] += 0.3 * np.sin(v[:, 0] * 0.9 + phase) * np.cos(v[:, 1] * 0.7)
    return v, np.array(mesh.faces)


def facts(points, vertices, faces):
    found = closest_points_on_mesh(points, vertices, faces)
    return Correspondence(found.distance, found.face, found.point)


def brute_force(points, vertices, faces):
    """Distance to the nearest of all ``faces``, pair by pair."""
    pair_point = np.repeat(np.arange(len(points)), len(faces))
    pair_face = np.tile(np.arange(len(faces)), len(points))
    point, _ = closest_point_on_triangles(points[pair_point], *(vertices[faces[pair_face, i]] for i in range(3)))
    return np.linalg.norm(point - points[pair_point], axis=1).reshape(len(points), len(faces)).min(axis=1)


def test_refresh_recomputes_exactly_the_stale_vertices_on_what_is_left():
    v1, f1 = wavy(24, 8.0, 1.0, 0.0, "cartilage")
    v2, f2 = wavy(30, 10.0, 0.0, 1.3, "bone")
    v2[:, :2] -= 1.0
    side = TrimmedSurface(v1, f1, facts(v1, v2, f2), normal_radius=0.0)
    other = TrimmedSurface(v2, f2, facts(v2, v1, f1), normal_radius=0.0)
    before = side.facts.copy()
    # Remove a band of the other surface across its middle, and a hole deep enough that
    # a vertex above it has none of its 16 nearest vertices left.
    centre = v2[f2].mean(axis=1)
    band = (np.abs(centre[:, 0] - 4.0) < 0.8) | (np.hypot(centre[:, 0] - 7.0, centre[:, 1] - 5.0) < 1.5)
    other.remove(band, 1)
    stale = refresh(side, other)
    # Exactly the vertices whose closest face went are recomputed.
    lost = ~other.face_alive[before.closest_face]
    assert len(stale) and np.array_equal(stale, np.flatnonzero(lost))
    alive_faces = f2[other.face_alive]
    distance = brute_force(v1[stale], v2, alive_faces)
    np.testing.assert_allclose(side.facts.distance[stale], distance, rtol=0, atol=1e-9)
    assert other.face_alive[side.facts.closest_face[stale]].all()
    np.testing.assert_allclose(np.linalg.norm(side.facts.closest_point[stale] - v1[stale], axis=1),
                               side.facts.distance[stale], rtol=1e-12)
    # The others keep their facts untouched.
    kept = np.setdiff1d(np.arange(len(v1)), stale)
    assert np.array_equal(side.facts.distance[kept], before.distance[kept])


def test_faces_around_lists_every_face_of_each_vertex_in_order():
    v, f = wavy(6, 3.0, 0.0, 0.0, "patch")
    side = TrimmedSurface(v, f, facts(v, v, f), normal_radius=0.0)
    vertices = np.array([0, 7, 20])
    expected = np.concatenate([np.flatnonzero((f == vertex).any(axis=1)) for vertex in vertices])
    assert np.array_equal(side.faces_around(vertices), expected)


def test_nearest_alive_is_the_nearest_alive_vertex_also_deep_inside_a_removed_region(monkeypatch):
    import cartpipe.geometry.trimming.surface as surface

    v, f = wavy(60, 10.0, 0.0, 0.4, "bone")
    side = TrimmedSurface(v, f, facts(v, v, f), normal_radius=0.0)
    centre = v[f].mean(axis=1)
    # A small hole (the 16 nearest suffice around it), a wide one (points at its middle
    # find no alive vertex among their 16 nor their 128 nearest).
    side.remove((np.hypot(centre[:, 0] - 2.0, centre[:, 1] - 2.0) < 0.4)
                | (np.hypot(centre[:, 0] - 6.5, centre[:, 1] - 6.5) < 2.5), 1)
    points = np.array([[2.0, 2.0, 0.5], [6.5, 6.5, 0.5], [6.5, 5.0, 0.2], [9.0, 1.0, 0.1], [6.4, 6.6, 3.0]])
    alive = v[side.vertex_alive]
    expected = np.linalg.norm(points[:, None, :] - alive[None, :, :], axis=2).min(axis=1)
    for most in (surface._NEAREST_TRIES_MOST, 128, 16):  # escalating, and the alive-vertex tree alone
        monkeypatch.setattr(surface, "_NEAREST_TRIES_MOST", most)
        bound, nearest = side.nearest_alive(points)
        np.testing.assert_allclose(bound, expected, rtol=0, atol=1e-12)
        assert side.vertex_alive[nearest].all()
        np.testing.assert_allclose(np.linalg.norm(v[nearest] - points, axis=1), bound, rtol=0, atol=1e-12)
