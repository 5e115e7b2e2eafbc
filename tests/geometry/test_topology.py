"""Tests of cartpipe.geometry.topology: the numpy proof of a closed, oriented surface.

The reference is manifold3d (its own halfedge code) together with the edge counts of
``edge_report``, which is what ``stitch`` used to run: the proof must accept and refuse
exactly the same meshes.
"""

import numpy as np
import pytest
import trimesh

from cartpipe.geometry.stitching import manifold_status
from cartpipe.geometry.topology import edge_report, prove_closed_manifold

TETRA_V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _cases():
    nan = TETRA_V.copy()
    nan[0, 0] = np.nan
    second = np.array([[1., 0, 1], [0, 1, 1], [0, 0, 2]])
    ring = trimesh.creation.torus(10.0, 3.0)
    sphere = trimesh.creation.icosphere(3)
    return {
        "tetrahedron": (TETRA_V, TETRA_F),
        "inside-out": (TETRA_V, TETRA_F[:, ::-1]),
        "unreferenced vertex": (np.vstack([TETRA_V, [[5., 5, 5]]]), TETRA_F),
        "two separate pieces": (np.vstack([TETRA_V, TETRA_V + 5]), np.vstack([TETRA_F, TETRA_F + 4])),
        "pieces touching at a vertex": (np.vstack([TETRA_V, second]),
                                        np.vstack([TETRA_F, [[3, 5, 4], [3, 4, 6], [3, 6, 5], [4, 5, 6]]])),
        "torus": (ring.vertices, ring.faces),
        "sphere": (sphere.vertices, sphere.faces),
        "open": (TETRA_V, TETRA_F[:3]),
        "duplicate face": (TETRA_V, np.vstack([TETRA_F, TETRA_F[:1]])),
        "one face flipped": (TETRA_V, np.vstack([TETRA_F[:3], TETRA_F[3:, ::-1]])),
        "four faces on an edge": (np.vstack([TETRA_V, [[0., -1, 0], [0, 0, -1]]]),
                                  np.vstack([TETRA_F, [[0, 1, 4], [0, 4, 5], [1, 5, 4], [0, 5, 1]]])),
        "two opposite faces only": (TETRA_V[:3], np.array([[0, 1, 2], [0, 2, 1]])),
        "tetrahedron and an opposite pair": (np.vstack([TETRA_V, TETRA_V[:3] + 9]),
                                             np.vstack([TETRA_F, [[4, 5, 6], [4, 6, 5]]])),
        "faces using a vertex twice": (TETRA_V, np.vstack([TETRA_F, [[0, 0, 1], [0, 1, 0]]])),
        "non-finite vertex": (nan, TETRA_F),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_the_proof_accepts_and_refuses_what_manifold3d_and_the_edge_counts_did(name):
    vertices, faces = _cases()[name]
    problem, genus = manifold_status(vertices, faces)
    accepted_before = problem is None and edge_report(faces).is_closed_oriented_manifold
    proof = prove_closed_manifold(vertices, faces)
    assert proof.proven == accepted_before, proof.problems
    if accepted_before:
        assert proof.genus == genus


def test_what_the_proof_reports():
    cases = _cases()
    assert prove_closed_manifold(*cases["torus"]).genus == 1
    assert prove_closed_manifold(*cases["pieces touching at a vertex"]).pinched_vertices == 1
    assert prove_closed_manifold(*cases["tetrahedron and an opposite pair"]).opposite_pairs == 1
    assert prove_closed_manifold(*cases["open"]).problems == ("3 boundary edges (holes or an open border)",)
    assert "non-finite" in prove_closed_manifold(*cases["non-finite vertex"]).problems[0]
    assert prove_closed_manifold(TETRA_V, TETRA_F + 1).problems == ("face indices outside 0..3",)
    assert prove_closed_manifold(TETRA_V, np.zeros((0, 3), dtype=int)).problems == ("no faces",)


def test_a_large_random_closed_surface_with_shuffled_faces():
    sphere = trimesh.creation.icosphere(6)
    faces = np.random.default_rng(3).permutation(sphere.faces)
    proof = prove_closed_manifold(sphere.vertices, faces)
    assert proof.proven and proof.genus == 0 and proof.pinched_vertices == 0
    broken = faces.copy()
    broken[10] = broken[10, ::-1]
    assert not prove_closed_manifold(sphere.vertices, broken).proven


def reference_edge_table(faces, n_vertices):
    """The edge table of before, written plainly: np.unique of the (low, high) rows with their inverse."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges, edge_of = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True)
    return edge_of.ravel(), edges


def reference_face_labels(faces):
    """Edge-connected components by breadth-first search over faces sharing an edge, numbered by first face."""
    from collections import defaultdict, deque

    on_edge = defaultdict(list)
    for face, (a, b, c) in enumerate(faces.tolist()):
        for edge in ((a, b), (b, c), (c, a)):
            on_edge[tuple(sorted(edge))].append(face)
    labels = np.full(len(faces), -1)
    label = 0
    for start in range(len(faces)):
        if labels[start] >= 0:
            continue
        labels[start], queue = label, deque([start])
        while queue:
            a, b, c = faces[queue.popleft()].tolist()
            for edge in ((a, b), (b, c), (c, a)):
                for other in on_edge[tuple(sorted(edge))]:
                    if labels[other] < 0:
                        labels[other] = label
                        queue.append(other)
        label += 1
    return labels


def messy_faces(rng, n_vertices=300, n_faces=700):
    """Random triangles, with repeated faces, flipped copies, degenerate faces and pieces touching at vertices."""
    faces = rng.integers(0, n_vertices, size=(n_faces, 3))
    faces = np.vstack([faces, faces[:40], faces[40:80, ::-1], [[5, 5, 6], [7, 7, 7]]])
    return faces[rng.permutation(len(faces))]


@pytest.mark.parametrize("seed", range(4))
def test_edge_table_is_the_unique_edges_and_their_inverse(seed):
    from cartpipe.geometry.topology import directed_edges, edge_table

    rng = np.random.default_rng(seed)
    faces = messy_faces(rng)
    edge_of, edges = edge_table(faces, 300)
    expected_of, expected_edges = reference_edge_table(faces, 300)
    np.testing.assert_array_equal(edges, expected_edges)
    np.testing.assert_array_equal(edge_of, expected_of)
    assert edge_of.dtype == np.int64 and not edge_of.flags.writeable and not edges.flags.writeable
    np.testing.assert_array_equal(np.sort(edges[edge_of], axis=1), np.sort(directed_edges(faces), axis=1))
    # the same table from any vertex bound, and from the argsort used when key and position overflow 63 bits
    np.testing.assert_array_equal(edge_table(faces)[0], edge_of)
    np.testing.assert_array_equal(edge_table(faces, 2**31)[0], edge_of)
    np.testing.assert_array_equal(edge_table(faces, 2**31)[1], edges)


def test_edge_table_of_no_faces():
    from cartpipe.geometry.topology import edge_table

    edge_of, edges = edge_table(np.zeros((0, 3), dtype=int), 5)
    assert edge_of.shape == (0,) and edges.shape == (0, 2)


@pytest.mark.parametrize("seed", range(4))
def test_face_labels_are_the_edge_connected_pieces_numbered_by_first_face(seed):
    from cartpipe.geometry.boundary import edge_connected_face_labels
    from cartpipe.geometry.topology import edge_table

    rng = np.random.default_rng(seed)
    # sparse random faces: many pieces, some joined only at a vertex
    faces = messy_faces(rng, n_vertices=900, n_faces=500)
    labels = edge_connected_face_labels(faces)
    np.testing.assert_array_equal(labels, reference_face_labels(faces))
    np.testing.assert_array_equal(edge_connected_face_labels(faces, edge_table(faces)[0]), labels)
    assert not labels.flags.writeable and labels.max() > 10


def test_face_labels_keep_pieces_touching_at_a_vertex_apart():
    from cartpipe.geometry.boundary import edge_connected_face_labels

    two = np.vstack([TETRA_F, [[3, 5, 4], [3, 4, 6], [3, 6, 5], [4, 5, 6]]])
    assert edge_connected_face_labels(two).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert edge_connected_face_labels(two[::-1]).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert edge_connected_face_labels(np.zeros((0, 3), dtype=int)).shape == (0,)


def test_a_submesh_of_whole_pieces_carries_its_face_labels_and_edge_table():
    """What a sub-mesh derives from its parent equals what it would compute from scratch."""
    from cartpipe.geometry.boundary import edge_connected_face_labels
    from cartpipe.geometry.topology import edge_table
    from cartpipe.values import Mesh

    rng = np.random.default_rng(7)
    faces = messy_faces(rng, n_vertices=900, n_faces=500)
    vertices = rng.normal(size=(900, 3))
    mesh = Mesh(vertices, faces)
    labels = mesh.face_labels
    _ = mesh.edge_table
    whole = np.isin(labels, [0, 3, 4, 9])
    split = whole.copy()
    split[np.flatnonzero(labels == 0)[:1]] = False  # a piece cut: its labels must be found anew
    for mask, carried in ((whole, True), (split, False)):
        sub = mesh.submesh(mask)
        assert ("face_labels" in sub._facts) == carried
        np.testing.assert_array_equal(sub.face_labels, edge_connected_face_labels(sub.faces))
        assert sub.face_labels.dtype == labels.dtype and not sub.face_labels.flags.writeable
        expected_of, expected_edges = edge_table(sub.faces, sub.n_vertices)
        np.testing.assert_array_equal(sub.edge_table[0], expected_of)
        np.testing.assert_array_equal(sub.edge_table[1], expected_edges)
