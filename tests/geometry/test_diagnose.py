"""diagnose: the counts of what is wrong with a mesh."""

import numpy as np

from cartpipe.geometry.diagnose import diagnose
from tests.conftest import icosphere_mesh


def dirty_sphere():
    sphere = icosphere_mesh(subdivisions=3)
    faces = sphere.faces.copy()
    faces[:20] = faces[:20, ::-1]  # a flipped patch
    vertices = np.vstack([sphere.vertices, sphere.vertices[:5]])  # unreferenced duplicates
    faces = np.vstack([faces, faces[30:33], [[0, 0, 1]]])  # duplicate faces and a degenerate one
    return sphere, vertices, faces


def test_diagnose_counts_every_problem():
    _, vertices, faces = dirty_sphere()
    report = diagnose(vertices, faces)
    assert report["duplicate_vertices"] == 5 and report["unreferenced_vertices"] == 5
    assert report["duplicate_faces"] == 3 and report["degenerate_faces"] == 1
    assert report["inconsistent_edges"] > 0 and not report["closed"]
    assert any("repair" in p for p in report["problems"])
