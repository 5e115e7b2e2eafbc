"""The averaging operator of the normals at scale, built from the edge table, against the plain sparse construction."""

import numpy as np
import pytest
import scipy.sparse as sp

from cartpipe.geometry.normals import averaging_operator, tilt_summary, vertex_normals_at_scale
from cartpipe.geometry.positions import surface_at_scale
from cartpipe.geometry.topology import edge_table
from tests.conftest import grid_patch, icosphere_mesh


def reference_operator(vertices, faces):
    """Row-stochastic (A + I) / degree from the six directed pairs of every face, through scipy's own products."""
    n = len(vertices)
    rows = faces[:, [0, 1, 2, 1, 2, 0]].ravel()
    cols = faces[:, [1, 2, 0, 0, 1, 2]].ravel()
    adjacency = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adjacency.data[:] = 1.0
    adjacency = adjacency + sp.identity(n, format="csr")
    step = (sp.diags(1.0 / np.asarray(adjacency.sum(axis=1)).ravel()) @ adjacency).tocsr()
    coo = step.tocoo()
    squared = np.sum((vertices[coo.row] - vertices[coo.col]) ** 2, axis=1) * coo.data
    used = np.bincount(faces.ravel(), minlength=n) > 0
    return step, float(np.bincount(coo.row, weights=squared, minlength=n)[used].mean() / 2.0)


def meshes():
    sphere = icosphere_mesh(subdivisions=3)
    patch = grid_patch(n=12, size=5.0)
    rng = np.random.default_rng(3)
    noisy = patch.vertices + rng.normal(0, 0.02, patch.vertices.shape)
    # A degenerate face (repeated corner), a duplicated face, an unused vertex.
    odd_faces = np.vstack([patch.faces, [[0, 0, 1]], patch.faces[:1]])
    odd_vertices = np.vstack([noisy, [[50.0, 50.0, 50.0]]])
    return {"sphere": (sphere.vertices, sphere.faces), "noisy patch": (noisy, patch.faces),
            "degenerate": (odd_vertices, odd_faces)}


@pytest.mark.parametrize("name", list(meshes()))
def test_operator_is_the_sparse_construction_bit_for_bit(name):
    vertices, faces = meshes()[name]
    step, variance = reference_operator(vertices, np.asarray(faces, np.int64))
    operator = averaging_operator(vertices, faces, edge_table(faces, len(vertices))[1])
    assert operator.step_variance == variance
    # Same rows, same order within each row, same values: every pass rounds alike.
    assert np.array_equal(operator.step.indptr, step.indptr)
    assert np.array_equal(operator.step.indices, step.indices)
    assert np.array_equal(operator.step.data, step.data)
    assert np.allclose(operator.step.sum(axis=1), 1.0)


def test_operator_without_edges_and_reused_gives_the_same_normals():
    vertices, faces = meshes()["noisy patch"]
    operator = averaging_operator(vertices, faces)
    assert np.array_equal(vertex_normals_at_scale(vertices, faces, 1.0),
                          vertex_normals_at_scale(vertices, faces, 1.0, operator=operator))
    raw = vertex_normals_at_scale(vertices, faces, 0.0)
    plain, given = surface_at_scale(vertices, faces, 1.0), surface_at_scale(vertices, faces, 1.0, operator=operator,
                                                                            raw_normals=raw)
    assert np.array_equal(plain[0], given[0]) and np.array_equal(plain[1], given[1])


def test_tilt_summary_over_rows():
    up = np.tile([0.0, 0.0, 1.0], (3, 1))
    tilted = np.array([[0.0, 0.0, 1.0], [0.0, np.sin(0.1), np.cos(0.1)], [0.0, 1.0, 0.0]])
    assert tilt_summary(tilted, up, np.array([True, True, False]))["max"] == round(np.degrees(0.1), 2)
    assert tilt_summary(np.zeros((2, 3)), up[:2]) == {}


def test_face_normals_at_scale_with_the_meshs_operator_are_the_same():
    from cartpipe.geometry.normals import face_normals_at_scale

    vertices, faces = meshes()["degenerate"]
    operator = averaging_operator(vertices, faces, edge_table(faces, len(vertices))[1])
    assert np.array_equal(face_normals_at_scale(vertices, faces, 1.0),
                          face_normals_at_scale(vertices, faces, 1.0, operator=operator))
