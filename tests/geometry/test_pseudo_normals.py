"""Angle-weighted pseudo-normals of the closest feature (cartpipe.geometry.pseudo_normals)."""

import numpy as np
import trimesh

from cartpipe.geometry.pseudo_normals import pseudo_normals


def test_face_edge_and_vertex_pseudo_normals_of_a_cube():
    cube = trimesh.creation.box()
    vertices, faces = cube.vertices, cube.faces
    # Inside a face: the face's normal.
    inner = pseudo_normals(vertices, faces, np.array([0]), np.array([[0.2, 0.3, 0.5]]))
    assert np.allclose(inner, cube.face_normals[:1])
    # On an edge between the top (+z) and a side face: their bisector.
    top = np.flatnonzero(cube.face_normals[:, 2] > 0.5)[0]
    for k in range(3):
        edge = [faces[top, (k + 1) % 3], faces[top, (k + 2) % 3]]
        sides = [f for f in range(len(faces)) if f != top and set(edge) <= set(faces[f])]
        barycentric = np.full((1, 3), 0.5)
        barycentric[0, k] = 0.0
        found = pseudo_normals(vertices, faces, np.array([top]), barycentric)[0]
        expected = cube.face_normals[top] + cube.face_normals[sides[0]]
        if abs(cube.face_normals[sides[0]] @ cube.face_normals[top]) < 0.5:  # a side, not the top's other half
            assert np.allclose(found, expected / np.linalg.norm(expected))
        else:  # the diagonal of the top face: flat, the top's normal
            assert np.allclose(found, cube.face_normals[top])
    # At a corner: along the diagonal, whatever face names it.
    corner = int(np.argmax(vertices.sum(axis=1)))
    rows = np.flatnonzero((faces == corner).any(axis=1))
    barycentric = (faces[rows] == corner).astype(float)
    assert np.allclose(pseudo_normals(vertices, faces, rows, barycentric), np.full((len(rows), 3), 3 ** -0.5))
