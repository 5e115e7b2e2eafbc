"""Geometry of the thickness maps: shared vertices, the wrong-input checks, the open-surface rule."""

import numpy as np
import pytest

from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.thickness import open_surface_thickness, refuse_identical, shared_vertices
from cartpipe.geometry.thickness.checks import refuse_coincident
from tests.conftest import grid_patch


def reference_shared(points, other):
    """Bytes of the three coordinates as one key, looked up with numpy's set membership."""
    def keys(p):
        return np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3).view(np.dtype((np.void, 24))).ravel()
    return np.isin(keys(points), keys(other))


def test_shared_vertices_bit_for_bit():
    rng = np.random.default_rng(7)
    grid = np.round(rng.random((4000, 3)) * 4) / 4  # many repeated coordinates and points
    other = np.round(rng.random((2500, 3)) * 4) / 4
    assert np.array_equal(shared_vertices(grid, other), reference_shared(grid, other))
    a = rng.random((3000, 3))
    b = np.vstack([rng.random((1000, 3)), a[::3], a[:10]])
    assert np.array_equal(shared_vertices(a, b), reference_shared(a, b))
    # -0.0 is not 0.0 bit for bit; NaN coordinates with the same bits are the same point.
    assert shared_vertices(np.array([[0.0, -0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]])).tolist() == [False]
    assert shared_vertices(np.array([[np.nan, 0.0, 1.0]]), np.array([[np.nan, 0.0, 1.0]])).tolist() == [True]
    assert shared_vertices(np.zeros((0, 3)), a).shape == (0,)


def test_identical_and_coincident_inputs_are_refused():
    patch = grid_patch(n=8, size=4.0)
    with pytest.raises(InputError, match="same surface"):
        refuse_identical(patch.vertices, patch.vertices[::-1], cartilage="c", bone="b")
    refuse_identical(patch.vertices, patch.vertices + 1.0)  # different surfaces: no error
    with pytest.raises(InputError, match="lies on the bone"):
        refuse_coincident(np.full(10, 0.001))


def test_open_surface_rule_on_parallel_plates():
    """A bone plate 1.5 mm under a larger cartilage plate: every ray reads 1.5 mm; reversed bone normals are refused."""
    bone = grid_patch(n=10, size=4.0)
    cartilage = grid_patch(n=14, size=8.0)
    lifted = cartilage.vertices - [2.0, 2.0, -1.5]
    result = open_surface_thickness(bone.vertices, bone.faces, lifted, cartilage.faces, normal_radius_mm=1.0)
    assert result.n_rays == bone.n_vertices and result.n_misses == 0
    assert np.allclose(result.thickness, 1.5, atol=1e-9)
    with pytest.raises(InputError, match="pointing away"):
        open_surface_thickness(bone.vertices, bone.faces[:, ::-1], lifted, cartilage.faces)


def test_a_max_distance_beyond_a_closed_bones_thickness_finds_no_cartilage_behind_it():
    """A closed 6 mm thick bone slab 2 mm under a cartilage plate. Cast backwards from the slab's
    underside, a ray crosses the slab and meets the cartilage at 8 mm: with max_distance above
    that, those vertices were read as meeting the cartilage behind them (the Lenhart patella at
    max_mm 18.5: 4019 rays with 19.6 % misses instead of 3291 and 1.8 %; from 19 mm exit 2,
    "the cartilage and the bone interpenetrate")."""
    import trimesh

    slab = trimesh.creation.box(extents=(10.0, 10.0, 6.0)).subdivide().subdivide().subdivide()
    cartilage = grid_patch(n=16, size=8.0)
    above = cartilage.vertices + [-4.0, -4.0, 5.0]  # the slab's top at z = 3: 2 mm of cartilage
    short, long = (open_surface_thickness(slab.vertices, slab.faces, above, cartilage.faces, max_distance=limit,
                                          normal_radius_mm=0.0) for limit in (5.0, 12.0))
    assert long.n_rays == short.n_rays > 0 and long.n_misses == short.n_misses
    assert long.counts["hits_behind"] == short.counts["hits_behind"] == 0
    assert np.nanmax(np.abs(long.thickness - 2.0)) < 1e-9


def test_mesh_face_normal_vectors_are_the_area_weighted_cross_products_the_kernels_pass_in():
    """thickness and contact hand ``mesh.face_normal_vectors`` to area-weighted vertex sums: they must stay twice-area long."""
    from cartpipe.geometry.areas import triangle_normals
    from cartpipe.values import Mesh

    patch = grid_patch(n=6, size=3.0)
    stretched = Mesh(patch.vertices * [1.0, 2.5, 1.0], patch.faces)
    assert np.array_equal(stretched.face_normal_vectors, triangle_normals(stretched.vertices, stretched.faces))
    assert np.allclose(np.linalg.norm(stretched.face_normal_vectors, axis=1) / 2.0, stretched.face_areas)


def test_mesh_face_normals_are_unit_and_point_like_the_cross_products():
    from cartpipe.values import Mesh

    patch = grid_patch(n=6, size=3.0)
    stretched = Mesh(patch.vertices * [1.0, 2.5, 1.0], patch.faces)
    assert np.allclose(np.linalg.norm(stretched.face_normals, axis=1), 1.0)
    assert np.allclose(stretched.face_normals * (2.0 * stretched.face_areas)[:, None], stretched.face_normal_vectors)


def odd_meshes():
    """A patch, then with a flipped face, a duplicated face, a degenerate face, a non-manifold fin and two parts."""
    from tests.conftest import icosphere_mesh

    patch = grid_patch(n=9, size=4.0)
    faces = np.asarray(patch.faces)
    flipped = faces.copy()
    flipped[5] = flipped[5, ::-1]
    n = patch.n_vertices
    fin = np.vstack([faces, [[faces[0, 0], faces[0, 1], n]]])
    sphere = icosphere_mesh(subdivisions=1)
    two_parts = np.vstack([faces, np.asarray(sphere.faces) + n + 1])
    return {"patch": (faces, n), "flipped": (flipped, n), "duplicated": (np.vstack([faces, faces[:3]]), n),
            "degenerate": (np.vstack([faces, [[0, 0, 1], [0, 0, 1]]]), n), "fin": (fin, n + 1),
            "two parts and an unused vertex": (two_parts, n + 1 + sphere.n_vertices)}


@pytest.mark.parametrize("name", list(odd_meshes()))
def test_the_checks_read_the_same_from_the_meshs_edge_table(name):
    from cartpipe.geometry.thickness.checks import repeated_directed_edges, vertex_components
    from cartpipe.geometry.topology import edge_table

    faces, n = odd_meshes()[name]
    edge_of, edges = edge_table(faces, n)
    # Repeated directed edges counted directly: each (a, b) pair beyond its first use.
    directed = [(int(a), int(b)) for face in faces for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0]))]
    expected = len(directed) - len(set(directed))
    assert repeated_directed_edges(faces, n) == expected == repeated_directed_edges(faces, n, edge_of)
    assert np.array_equal(vertex_components(faces, n), vertex_components(faces, n, edges))
