import numpy as np

from cartpipe.values import Mesh
from cartpipe.geometry.components import face_components
from cartpipe.kernels.largest_component import largest_component
from tests.conftest import grid_patch, icosphere_mesh


def with_fragments(mesh, n_fragments=3):
    vertices, faces = [mesh.vertices], [mesh.faces]
    offset = mesh.n_vertices
    for k in range(n_fragments):
        vertices.append(np.array([[0, 0, 50.0 + k], [1, 0, 50 + k], [0, 1, 50 + k]]))
        faces.append(np.array([[offset, offset + 1, offset + 2]]))
        offset += 3
    thickness = np.arange(offset, dtype=float)
    return Mesh.from_arrays(np.concatenate(vertices), np.concatenate(faces), label="scan",
                            vertex_fields={"thickness": thickness})


def test_fragments_are_dropped_and_reported(ctx):
    sphere = icosphere_mesh(subdivisions=2)
    kept = largest_component(ctx, with_fragments(sphere))
    assert kept.n_faces == sphere.n_faces and kept.n_vertices == sphere.n_vertices
    np.testing.assert_array_equal(kept.vertex_fields["thickness"], np.arange(sphere.n_vertices))
    assert ctx.report == {"components": 4, "components_dropped": 3, "faces_dropped": 3}
    assert kept.label == "scan"


def test_single_component_is_returned_unchanged_and_idempotent(ctx):
    patch = grid_patch()
    assert largest_component(ctx, patch) is patch
    assert len(np.unique(face_components(patch.faces, patch.n_vertices))) == 1


def test_dropping_a_substantial_part_is_warned_about(ctx):
    # A second plateau is not debris: largest_component measures the largest part only, and says so.
    left, right = grid_patch(n=10, label="tibia"), grid_patch(n=8)
    two = Mesh.from_arrays(np.r_[left.vertices, right.vertices + [20.0, 0, 0]],
                           np.r_[left.faces, right.faces + left.n_vertices], label="tibia")
    assert largest_component(ctx, two).n_faces == left.n_faces
    assert any("dropped 1 other substantial part" in w and "drop_debris" in w for w in ctx.warnings)
    ctx.warnings.clear()
    largest_component(ctx, with_fragments(icosphere_mesh(subdivisions=2)))  # specks: no warning
    assert not ctx.warnings
