import numpy as np
import pytest
import triangle

from cartpipe.geometry.boundary import boundary_loops, edge_connected_face_labels, edge_table, loop_lengths, pinched_vertices, unpinched_faces
from tests.conftest import grid_patch


def signed_area(points):
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def assert_loops_walk_face_edges(faces, loops):
    directed = {tuple(e) for f in faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    for loop in loops:
        assert all((int(a), int(b)) in directed for a, b in zip(loop, np.roll(loop, -1)))


def perforated_square(n_holes, seed=0):
    """A 10 x 10 square with ``n_holes`` small square holes, triangulated by Triangle."""
    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    points, segments, holes = [corners], [np.c_[np.arange(4), (np.arange(4) + 1) % 4]], []
    centres = np.stack(np.meshgrid(np.arange(1, 10), np.arange(1, 10)), -1).reshape(-1, 2)
    for centre in centres[rng.choice(len(centres), n_holes, replace=False)]:
        start = sum(len(p) for p in points)
        points.append(centre + 0.2 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]))
        segments.append(start + np.c_[np.arange(4), (np.arange(4) + 1) % 4])
        holes.append(centre)
    mesh = triangle.triangulate({"vertices": np.concatenate(points), "segments": np.concatenate(segments),
                                 "holes": np.array(holes)}, "pq30a0.05")
    return np.c_[mesh["vertices"], np.zeros(len(mesh["vertices"]))], mesh["triangles"]


def test_outer_border_runs_counter_clockwise_from_its_smallest_vertex():
    patch = grid_patch(n=5, size=5.0)
    (loop,) = boundary_loops(patch.faces)
    assert len(loop) == 20 and loop[0] == loop.min()
    assert signed_area(patch.vertices[loop]) == pytest.approx(25.0)
    assert_loops_walk_face_edges(patch.faces, [loop])


def test_holes_run_clockwise_and_every_loop_is_found():
    vertices, faces = perforated_square(30)
    loops = boundary_loops(faces)
    assert len(loops) == 31
    areas = sorted(signed_area(vertices[loop]) for loop in loops)
    assert areas[-1] == pytest.approx(100.0) and all(a == pytest.approx(-0.16) for a in areas[:-1])
    assert [loop[0] for loop in loops] == sorted(loop[0] for loop in loops)
    assert_loops_walk_face_edges(faces, loops)
    assert loop_lengths(vertices, loops).max() == pytest.approx(40.0)


def test_two_disks_touching_at_a_vertex_give_two_loops_through_it():
    bowtie = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5], [0, 5, 6]])
    loops = boundary_loops(bowtie)
    assert [loop.tolist() for loop in loops] == [[0, 1, 2, 3], [0, 4, 5, 6]]
    assert pinched_vertices(bowtie).tolist() == [0]
    assert edge_connected_face_labels(bowtie).tolist() == [0, 0, 1, 1]


def test_a_notch_touching_the_border_gives_one_loop_visiting_the_pinch_twice():
    # Remove one triangle of a fan around a border vertex: the border now dips into
    # the gap and comes back to the same vertex.
    patch = grid_patch(n=4, size=4.0)
    vertex = int(np.flatnonzero((patch.vertices[:, :2] == [2.0, 0.0]).all(axis=1))[0])
    around = np.flatnonzero((patch.faces == vertex).any(axis=1))
    on_border_row = (patch.vertices[patch.faces[around]][:, :, 1] == 0).sum(axis=1)
    (cut,) = around[on_border_row == 1]  # the one face at the vertex with no border edge
    faces = np.delete(patch.faces, cut, axis=0)
    (loop,) = boundary_loops(faces)
    assert np.count_nonzero(loop == vertex) == 2
    assert_loops_walk_face_edges(faces, [loop])
    keep = unpinched_faces(faces)
    assert 0 < np.count_nonzero(~keep) < 4 and len(pinched_vertices(faces[keep])) == 0


def test_unpinching_repeats_until_no_pinch_is_left():
    # A chain of triangles hanging on by single vertices: each removal pinches the next.
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [2, 6, 7], [7, 8, 9]])
    assert unpinched_faces(faces).tolist() == [True, True, True, True, False, False]


def test_inconsistent_winding_is_reported():
    with pytest.raises(ValueError, match="winding"):
        boundary_loops(np.array([[0, 1, 2], [0, 3, 2]]))


def test_closed_mesh_has_no_loops(sphere):
    assert boundary_loops(sphere.faces) == []


def test_edge_table_matches_a_row_wise_unique():
    _, faces = perforated_square(5, seed=3)
    edge_of, edges = edge_table(faces)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    reference, inverse = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True)
    assert np.array_equal(edges, reference) and np.array_equal(edge_of, inverse.ravel())
