"""Tests of :class:`cartpipe.geometry.closest_point.TriangleMeshIndex`'s face search on awkward meshes."""

from __future__ import annotations

import numpy as np
import pytest

from cartpipe.geometry.accelerators import SWITCH, optional_module
from cartpipe.geometry.closest_point import (FLOAT32_SEARCH_SLACK, TriangleMeshIndex, _FcpwFaceSearch,
                                             _LibiglFaceSearch, closest_point_on_triangles)


@pytest.fixture(autouse=True, params=["accelerated", "libigl"])
def face_search(request, monkeypatch):
    """Every test runs on both face searches: fcpw's where it is installed, and libigl's alone."""
    if request.param == "libigl":
        monkeypatch.setenv(SWITCH, "off")
    elif optional_module("fcpw") is None:
        pytest.skip("fcpw is not installed here (no wheel for this platform) or CARTPIPE_ACCELERATORS "
                    "is off: the libigl run covers it")
    return request.param


def brute_force(points, vertices, faces):
    """Distance from every point to every face (closest_point_on_triangles), minimum per point."""
    n, m = len(points), len(faces)
    corners = [np.tile(vertices[faces[:, i]], (n, 1)) for i in range(3)]
    repeated = np.repeat(points, m, axis=0)
    closest, _ = closest_point_on_triangles(repeated, *corners)
    return np.linalg.norm(closest - repeated, axis=1).reshape(n, m).min(axis=1)


def test_isolated_point_faces_are_found():
    # fcpw's triangle test cannot measure a face whose corners coincide; a k-d tree answers those.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [-4, 2, 1]])
    faces = np.array([[0, 1, 2], [3, 3, 3], [4, 4, 4]])
    points = np.array([[0.2, 0.2, 1.0], [5, 5, 4.5], [-4, 2, 1.25], [2, 2, 2]])
    found = TriangleMeshIndex(vertices, faces).exact(points)
    assert found.face.tolist() == [0, 1, 2, 0]
    assert np.allclose(found.distance, brute_force(points, vertices, faces), atol=1e-12)


def test_a_mesh_of_point_faces_only():
    vertices = np.array([[0.0, 0, 0], [3, 0, 0]])
    found = TriangleMeshIndex(vertices, np.array([[0, 0, 0], [1, 1, 1]])).exact(np.array([[2.5, 1, 0]]))
    assert found.face.tolist() == [1] and found.distance[0] == pytest.approx(np.hypot(0.5, 1))


def test_duplicate_vertices_make_point_faces_too():
    # Three distinct indices at one position: a point to fcpw, so the k-d tree takes it.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [9, 9, 9], [9, 9, 9], [9, 9, 9]])
    found = TriangleMeshIndex(vertices, np.array([[0, 1, 2], [3, 4, 5]])).exact(np.array([[9, 9, 8.0]]))
    assert found.face.tolist() == [1] and found.distance[0] == pytest.approx(1.0)


def test_segment_faces_are_searched_as_segments():
    # B's border index is a mesh of segments (i, j, j): it must be searched exactly.
    rng = np.random.default_rng(0)
    vertices = rng.uniform(0, 10, (200, 3))
    ends = rng.integers(0, 200, (300, 2))
    faces = np.column_stack([ends, ends[:, 1]])
    points = rng.uniform(-1, 11, (2000, 3))
    found = TriangleMeshIndex(vertices, faces).exact(points)
    brute = brute_force(points, vertices, faces)
    assert (found.distance >= brute - 1e-12).all()
    assert (found.distance <= brute + FLOAT32_SEARCH_SLACK * (5 + brute)).all()


@pytest.mark.parametrize("width_mm", [1e-3, 1e-6, 1e-7, 0.0])
def test_slivers_are_found(width_mm):
    # 3 mm long slivers in a 10 mm cloud (a float32 unit of the half extent: 3e-7 mm).
    # fcpw's triangle test returned faces up to 0.77 mm too far at 1e-6 mm (about 2 units),
    # so those are searched as their longest edge; 1e-3 mm is an ordinary triangle to it.
    rng = np.random.default_rng(0)
    start = rng.uniform(0, 10, (200, 3))
    direction = rng.normal(size=(200, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    across = np.cross(direction, rng.normal(size=(200, 3)))
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    vertices = np.vstack([start, start + 3 * direction, start + 1.5 * direction + width_mm * across])
    faces = np.arange(600).reshape(3, 200).T
    points = rng.uniform(-1, 11, (2000, 3))
    found = TriangleMeshIndex(vertices, faces).exact(points)
    brute = brute_force(points, vertices, faces)
    assert (found.distance >= brute - 1e-12).all()
    assert (found.distance <= brute + FLOAT32_SEARCH_SLACK * (6 + brute)).all()


def test_far_from_the_origin_is_as_precise_as_near_it():
    # The search shifts coordinates to the mesh's centre before rounding them to float32.
    rng = np.random.default_rng(1)
    vertices = rng.uniform(0, 10, (300, 3))
    faces = rng.integers(0, 300, (400, 3))
    points = rng.uniform(0, 10, (500, 3))
    offset = np.array([1e5, -2e5, 3e5])
    near = TriangleMeshIndex(vertices, faces).exact(points)
    far = TriangleMeshIndex(vertices + offset, faces).exact(points + offset)
    brute = brute_force(points, vertices, faces)
    slack = FLOAT32_SEARCH_SLACK * (5 + brute)
    assert (near.distance <= brute + slack).all()
    assert (far.distance <= brute + slack + 1e-9).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_points_are_refused(bad):
    index = TriangleMeshIndex(np.eye(3), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="non-finite"):
        index.exact(np.array([[bad, 0, 0]]))


def test_unused_vertices_do_not_matter():
    # Neither a NaN nor a far-away vertex that no face uses changes the search.
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0], [1e9, 1e9, 1e9]])
    found = TriangleMeshIndex(vertices, np.array([[0, 1, 2]])).exact(np.array([[0.25, 0.25, 1.0]]))
    assert found.face.tolist() == [0] and found.distance[0] == pytest.approx(1.0)


def test_the_face_search_is_the_one_asked_for(face_search):
    index = TriangleMeshIndex(np.eye(3), np.array([[0, 1, 2]]))
    index.exact(np.zeros((1, 3)))
    expected = _LibiglFaceSearch if face_search == "libigl" else _FcpwFaceSearch
    assert type(index._face_search) is expected


def test_slivers_of_every_width_and_point_faces_together(face_search):
    # libigl's float64 search has no float32 slack: the face it finds is the minimum up to
    # rounding, degenerate faces included (its triangle test failed below ~1e-14 of the
    # length, so slivers narrower than 1e-9 of it are searched as their longest edge, at
    # most that width farther). fcpw's is within FLOAT32_SEARCH_SLACK.
    rng = np.random.default_rng(5)
    start = rng.uniform(0, 10, (150, 3))
    direction = rng.normal(size=(150, 3))
    across = np.cross(direction, rng.normal(size=(150, 3)))
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    widths = np.repeat([0.0, 1e-15, 1e-12, 1e-3, 0.5], 30)[:, None]
    vertices = np.vstack([start, start + direction, start + 0.5 * direction + widths * across, [[4, 4, 4]] * 3])
    faces = np.vstack([np.arange(450).reshape(3, 150).T, [[450, 451, 452]]])
    points = rng.uniform(-1, 11, (1500, 3))
    found = TriangleMeshIndex(vertices, faces).exact(points)
    brute = brute_force(points, vertices, faces)
    assert (found.distance >= brute - 1e-12).all()
    if face_search == "libigl":
        assert (found.distance <= brute + 1e-9 * np.linalg.norm(direction, axis=1).max()).all()
    else:
        assert (found.distance <= brute + FLOAT32_SEARCH_SLACK * (6 + brute)).all()
