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
