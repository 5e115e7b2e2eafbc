"""Tests of the ``distance`` kernel and the closest-point helpers it is built on."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cartpipe.errors import KernelError
from cartpipe.apps.synth import SpecimenParams, generate_specimen
from cartpipe.values import Mesh
from cartpipe.geometry.closest_point import FLOAT32_SEARCH_SLACK, TriangleMeshIndex, closest_point_on_triangles
from cartpipe.kernels.distance import FIELDS, distance
from cartpipe.geometry.accelerators import SWITCH
from cartpipe.geometry.closest_point import closest_on_boundary, closest_points_on_mesh
from tests.conftest import grid_patch

ACCURACY_MM = 1e-9


def search_slack(vertices, distance):
    """How much nearer than the face exact() found another face may be (its float32 search)."""
    return FLOAT32_SEARCH_SLACK * (np.ptp(vertices, axis=0).max() / 2 + distance)


def assert_exact(found_distance, brute, vertices):
    """``found_distance`` is a distance to the mesh, and the minimum up to the float32 search slack."""
    assert (found_distance >= brute - ACCURACY_MM).all()
    assert (found_distance <= brute + search_slack(vertices, brute)).all()


@pytest.fixture(scope="module")
def layer(tmp_path_factory):
    """A synthetic cartilage-on-bone layer with scan noise, holes and a bone overhang."""
    params = SpecimenParams.create("layer", faces=12000, seed=3, noise_mm=0.03, holes=2, overhang_mm=1.0)
    folder = generate_specimen(params, tmp_path_factory.mktemp("layer"))
    meshes = {}
    for name in ("cartilage", "bone"):
        tm = trimesh.load(folder / f"{name}.ply", process=False)
        meshes[name] = Mesh.from_arrays(tm.vertices, tm.faces, label=name)
    return meshes["cartilage"], meshes["bone"]


def brute_force_distance(points, vertices, faces, chunk=16):
    """Distance to the nearest triangle, by a formulation independent of Ericson's regions.

    Project onto each triangle's plane; if the projection is inside (barycentric
    coordinates from the 2x2 normal equations), the distance is the height, otherwise the
    nearest of the three edges.
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    e0, e1 = b - a, c - a
    g00, g01, g11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    det = g00 * g11 - g01 ** 2
    normal = np.cross(e0, e1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    result = np.empty(len(points))
    for lo in range(0, len(points), chunk):
        p = points[lo:lo + chunk, None, :]
        ap = p - a
        r0, r1 = np.einsum("pfi,fi->pf", ap, e0), np.einsum("pfi,fi->pf", ap, e1)
        s, t = (g11 * r0 - g01 * r1) / det, (g00 * r1 - g01 * r0) / det
        inside = (s >= 0) & (t >= 0) & (s + t <= 1)
        height = np.abs(np.einsum("pfi,fi->pf", ap, normal))
        edges = [segment_distance(p, start, end) for start, end in ((a, b), (b, c), (c, a))]
        result[lo:lo + chunk] = np.where(inside, height, np.minimum.reduce(edges)).min(axis=1)
    return result


def segment_distance(p, start, end):
    direction = end - start
    t = np.clip(np.einsum("pfi,fi->pf", p - start, direction) / np.einsum("fi,fi->f", direction, direction), 0, 1)
    return np.linalg.norm(p - (start + t[..., None] * direction), axis=2)


# closest_point_on_triangles ---------------------------------------------------------------
def test_closest_point_on_triangles_is_on_the_triangle_and_nearer_than_any_sample():
    rng = np.random.default_rng(0)
    n = 3000
    a, b, c = (rng.normal(size=(n, 3)) for _ in range(3))
    c[:300] = a[:300] + 0.3 * (b[:300] - a[:300])  # collinear corners
    b[300:600] = a[300:600]  # two corners coincide
    c[600:700] = a[600:700] = b[600:700]  # a single point
    points = 2.0 * rng.normal(size=(n, 3))
    closest, weights = closest_point_on_triangles(points, a, b, c)
    assert np.all(weights >= -1e-12) and np.allclose(weights.sum(axis=1), 1.0)
    assert np.allclose(closest, weights[:, :1] * a + weights[:, 1:2] * b + weights[:, 2:] * c)
    found = np.linalg.norm(closest - points, axis=1)
    samples = rng.dirichlet([1, 1, 1], size=400)
    sampled = np.einsum("sk,nkj->nsj", samples, np.stack([a, b, c], axis=1))
    nearest_sample = np.linalg.norm(sampled - points[:, None], axis=2).min(axis=1)
    assert np.all(found <= nearest_sample + 1e-12)


def test_closest_point_on_triangles_agrees_with_brute_force_on_proper_triangles():
    rng = np.random.default_rng(1)
    vertices = rng.normal(size=(60, 3))
    faces = rng.choice(60, size=(20, 3), replace=False)
    points = 3.0 * rng.normal(size=(200, 3))
    pairs = np.repeat(points, len(faces), axis=0)
    tiled = np.tile(faces, (len(points), 1))
    closest, _ = closest_point_on_triangles(pairs, *(vertices[tiled[:, i]] for i in range(3)))
    ours = np.linalg.norm(closest - pairs, axis=1).reshape(len(points), -1).min(axis=1)
    assert np.abs(ours - brute_force_distance(points, vertices, faces)).max() < 1e-12


# closest_points_on_mesh -----------------------------------------------------------------
@pytest.mark.parametrize("direction", ["cartilage_to_bone", "bone_to_cartilage"])
def test_exact_agrees_with_brute_force_on_500_vertices(layer, direction):
    cartilage, bone = layer
    measured, other = (cartilage, bone) if direction == "cartilage_to_bone" else (bone, cartilage)
    found = closest_points_on_mesh(measured.vertices, other.vertices, other.faces, method="exact")
    sample = np.random.default_rng(7).choice(measured.n_vertices, 500, replace=False)
    brute = brute_force_distance(measured.vertices[sample], other.vertices, other.faces)
    assert_exact(found.distance[sample], brute, other.vertices)
    # The reported point and face are consistent with the distance.
    on_face = np.einsum("nk,nkj->nj", found.barycentric, other.vertices[other.faces[found.face]])
    assert np.allclose(on_face, found.point, atol=1e-12)
    assert np.allclose(np.linalg.norm(found.point - measured.vertices, axis=1), found.distance, atol=1e-12)


def test_exact_never_exceeds_paper_and_paper_is_sometimes_wrong_on_a_noisy_layer(layer):
    cartilage, bone = layer
    index = TriangleMeshIndex(bone.vertices, bone.faces)
    paper = index.paper(cartilage.vertices)
    exact = index.exact(cartilage.vertices)
    slack = search_slack(bone.vertices, exact.distance)
    assert np.all(exact.distance <= paper.distance + slack)
    assert np.count_nonzero(paper.distance - exact.distance > 100 * slack) > 0
    # The paper's method starts from the nearest vertex; exact does not search for it.
    assert exact.nearest_vertex is None
    assert np.array_equal(paper.nearest_vertex, index.nearest_vertices(cartilage.vertices)[1])


def test_results_come_back_in_the_callers_order(layer):
    cartilage, bone = layer
    index = TriangleMeshIndex(bone.vertices, bone.faces)
    shuffle = np.random.default_rng(4).permutation(cartilage.n_vertices)
    for method in ("exact", "paper"):
        in_order = index.closest_points(cartilage.vertices, method)
        shuffled = index.closest_points(cartilage.vertices[shuffle], method)
        assert np.array_equal(shuffled.face, in_order.face[shuffle])
        assert np.array_equal(shuffled.distance, in_order.distance[shuffle])


def test_nearest_vertex_is_the_true_nearest_vertex(layer):
    cartilage, bone = layer
    found = TriangleMeshIndex(bone.vertices, bone.faces).exact(cartilage.vertices, with_nearest_vertex=True)
    sample = np.random.default_rng(2).choice(cartilage.n_vertices, 300, replace=False)
    gaps = np.linalg.norm(cartilage.vertices[sample, None] - bone.vertices[None], axis=2)
    chosen = gaps[np.arange(len(sample)), found.nearest_vertex[sample]]
    assert np.array_equal(chosen, gaps.min(axis=1))
    distance_to_vertex, index = TriangleMeshIndex(bone.vertices, bone.faces).nearest_vertices(cartilage.vertices[sample])
    assert np.allclose(distance_to_vertex, gaps.min(axis=1), rtol=0, atol=1e-12)
    assert np.array_equal(index, gaps.argmin(axis=1))


def fig5_mesh():
    """Grabner et al. Fig. 5: a big triangle passes under v0 while its corners are far away.

    The query point v0 = (0, 0, 1) is 1 mm above the big triangle (corners ~10 mm off),
    but its nearest vertex v1 = (0, 0, 2.2) belongs to a small triangle rising away from it
    (nearest point 1.2 mm away, at v1).
    """
    vertices = np.array([[-10.0, -5, 0], [10, -5, 0], [0, 10, 0],
                         [0.0, 0, 2.2], [1, 0, 3], [0, 1, 3]])
    return vertices, np.array([[0, 1, 2], [3, 4, 5]])


def test_fig5_paper_misses_the_true_minimum_and_exact_finds_it():
    vertices, faces = fig5_mesh()
    query = np.array([[0.0, 0.0, 1.0]])
    paper = closest_points_on_mesh(query, vertices, faces, method="paper")
    exact = closest_points_on_mesh(query, vertices, faces, method="exact")
    assert paper.nearest_vertex.tolist() == [3]
    assert paper.distance[0] == pytest.approx(1.2) and paper.face.tolist() == [1]
    assert exact.distance[0] == pytest.approx(1.0) and exact.face.tolist() == [0]
    assert np.allclose(exact.point, [[0.0, 0.0, 0.0]])


def test_far_points_and_a_mesh_of_big_and_small_triangles_are_exact():
    # Radius bands and repeated certification rounds: a fine patch with a few huge triangles
    # next to it, queried from near and far.
    patch = grid_patch(n=40, size=10.0)
    big = np.array([[-200.0, -200, 5], [200, -200, 5], [0, 300, 5]])
    vertices = np.vstack([patch.vertices, big])
    faces = np.vstack([patch.faces, [[len(patch.vertices), len(patch.vertices) + 1, len(patch.vertices) + 2]]])
    rng = np.random.default_rng(4)
    points = np.vstack([rng.uniform(-5, 15, (300, 3)), rng.uniform(-300, 300, (100, 3))])
    found = closest_points_on_mesh(points, vertices, faces)
    assert_exact(found.distance, brute_force_distance(points, vertices, faces), vertices)


# closest_on_boundary --------------------------------------------------------------------
def test_closest_on_boundary_on_an_open_patch():
    patch = grid_patch(n=4, size=4.0)  # 1 mm squares over [0, 4]^2 in z = 0
    points = np.array([
        [2.0, 2.0, 1.0],  # above an interior vertex
        [1.5, 1.3, 0.5],  # above an interior face
        [5.0, 1.5, 0.3],  # past the edge x = 4
        [6.0, 7.0, 1.0],  # past the corner (4, 4)
        [2.5, -3.0, 0.0],  # past the edge y = 0, in the patch's plane
        [0.0, 2.0, 2.0],  # above a boundary vertex
    ])
    found = closest_points_on_mesh(points, patch.vertices, patch.faces)
    on_boundary = closest_on_boundary(patch.faces, patch.n_vertices, found.face, found.barycentric)
    assert on_boundary.tolist() == [False, False, True, True, True, True]
    assert np.allclose(found.point[[2, 3, 4]], [[4.0, 1.5, 0.0], [4.0, 4.0, 0.0], [2.5, 0.0, 0.0]])


# The kernel -----------------------------------------------------------------------------
def test_kernel_adds_all_fields_to_both_meshes(ctx, layer):
    cartilage, bone = layer
    out_cartilage, out_bone = distance(ctx, cartilage, bone, method="exact", both=True)
    for mesh, other in ((out_cartilage, bone), (out_bone, cartilage)):
        f = mesh.vertex_fields
        n = mesh.n_vertices
        assert set(FIELDS) <= set(f)
        assert f["distance"].shape == (n,) and f["distance"].dtype == np.float64
        assert f["closest_point"].shape == (n, 3) and f["closest_point"].dtype == np.float64
        assert f["closest_face"].shape == (n,) and np.issubdtype(f["closest_face"].dtype, np.integer)
        assert f["closest_on_boundary"].shape == (n,) and f["closest_on_boundary"].dtype == bool
        assert f["closest_face"].max() < other.n_faces
        # Rule (a) of trimming reads the closest point, so no nearest-vertex search is made.
        assert "nearest_vertex" not in f
        assert np.all(f["distance"] >= 0)
    assert np.array_equal(out_cartilage.vertices, cartilage.vertices) and out_cartilage.label == "cartilage"
    # The bone overhangs the cartilage: those bone vertices find the cartilage rim.
    assert out_bone.vertex_fields["closest_on_boundary"].sum() > 0
    report = {d["from"]: d for d in ctx.report["directions"]}
    assert set(report) == {"cartilage", "bone"} and ctx.report["method"] == "exact"
    assert report["cartilage"]["to"] == "bone"
    assert report["cartilage"]["distance_max_mm"] == pytest.approx(out_cartilage.vertex_fields["distance"].max())
    assert not cartilage.vertex_fields and not bone.vertex_fields  # inputs untouched


def test_kernel_paper_method_and_one_direction(ctx, layer):
    cartilage, bone = layer
    out_cartilage, out_bone = distance(ctx, cartilage, bone, method="paper", both=False)
    assert out_bone is bone
    paper = closest_points_on_mesh(cartilage.vertices, bone.vertices, bone.faces, method="paper")
    assert np.array_equal(out_cartilage.vertex_fields["distance"], paper.distance)
    assert [d["from"] for d in ctx.report["directions"]] == ["cartilage"]


def test_kernel_refuses_a_mesh_without_faces(ctx):
    patch = grid_patch(n=2)
    empty = Mesh.from_arrays(np.zeros((3, 3)), np.zeros((0, 3), dtype=np.int64), label="empty")
    with pytest.raises(KernelError, match="no faces"):
        distance(ctx, patch, empty, method="exact", both=True)


def test_kernel_through_the_command_line(tmp_path):
    from tests.conftest import run_cli

    params = SpecimenParams.create("layer", faces=3000, seed=1)
    folder = generate_specimen(params, tmp_path / "layer")
    pipeline = tmp_path / "distance.yaml"
    pipeline.write_text(
        "name: distance\n"
        "inputs:\n"
        "  cartilage: {description: cartilage scan, glob: 'cartilage.ply'}\n"
        "  bone: {description: bone scan, glob: 'bone.ply'}\n"
        "steps:\n"
        "  - load: {path: '${cartilage}'}\n"
        "  - load: {path: '${bone}'}\n"
        "  - distance: {method: exact}\n"
    )
    completed = run_cli("run", pipeline, folder, "--json")
    assert completed.returncode == 0, completed.stderr
    assert "distance" in completed.stdout and "vertices_closest_on_boundary" in completed.stdout


def test_patellar_cartilage_over_bone_on_real_data(real_data, ctx):
    folder = real_data / "knee-lenhart2015"
    meshes = []
    for name in ("lenhart2015-R-patella-cartilage.stl", "lenhart2015-R-patella-bone.stl"):
        tm = trimesh.load(folder / name, process=False)
        meshes.append(Mesh.from_arrays(1000.0 * tm.vertices, tm.faces, label=name.split("-")[3]))
    cartilage, _ = distance(ctx, *meshes, method="exact", both=False)
    thickness = cartilage.vertex_fields["distance"]
    # docs/methods/thickness.md, thickness on real joints: the patella about 2 mm median, 4 mm max.
    assert np.median(thickness) == pytest.approx(2.0, abs=0.3) and thickness.max() == pytest.approx(4.1, abs=0.3)
    sample = np.random.default_rng(0).choice(cartilage.n_vertices, 200, replace=False)
    brute = brute_force_distance(cartilage.vertices[sample], meshes[1].vertices, meshes[1].faces)
    assert_exact(thickness[sample], brute, meshes[1].vertices)


# plausibility: identical and interpenetrating inputs ----------------------------------------
def test_the_same_surface_given_as_both_inputs_is_named(ctx, layer):
    cartilage, _ = layer
    copy = cartilage.replace(label="bone")
    with pytest.raises(KernelError, match="cartilage and bone are the same surface: 100 % of cartilage's "
                                          "vertices and 100 % of bone's vertices"):
        distance(ctx, cartilage, copy, method="exact", both=True)
    with pytest.raises(KernelError, match="same surface"):
        distance(ctx, cartilage, copy, method="exact", both=False)


def test_cartilage_pushed_into_the_bone_is_named_interpenetrating(ctx, layer):
    cartilage, bone = layer
    # The layer (noise 0.03 mm, holes, overhang) is accepted: nothing lies behind.
    distance(ctx, cartilage, bone, method="exact", both=True)
    assert ctx.report["directions"][0]["behind_share"] < 0.01
    normals = trimesh.Trimesh(cartilage.vertices, cartilage.faces, process=False).vertex_normals
    pushed = Mesh.from_arrays(cartilage.vertices - 1.5 * normals, cartilage.faces, label="cartilage")
    with pytest.raises(KernelError, match=r"cartilage and bone interpenetrate: \d+ % of cartilage's area lies "
                                          r"behind bone") as refused:
        distance(ctx, pushed, bone, method="exact", both=True)
    share = float(str(refused.value).split("interpenetrate: ")[1].split(" %")[0])
    assert 20 <= share <= 50
    # Surfaces in contact may cross: the check is a declared bound.
    distance(ctx, pushed, bone, method="exact", both=True, max_behind_fraction=0.5)


def test_paired_parts_are_measured_against_their_own_partner_only(ctx):
    # Two plateaus 2 mm over two bone patches; plateau 0's inner rim is nearer to patch 1's
    # raised edge than to its own patch, so whole-mesh distances would cross pairs.
    def patch(x, z, pair):
        p = grid_patch(n=10, size=10.0, z=z)
        return p.vertices + [x, 0, 0], p.faces, np.full(p.n_vertices, pair), np.full(p.n_faces, pair)

    def joined(parts, label):
        vertices, faces, vpair, fpair, offset = [], [], [], [], 0
        for v, f, vp, fp in parts:
            vertices.append(v), faces.append(f + offset), vpair.append(vp), fpair.append(fp)
            offset += len(v)
        return Mesh.from_arrays(np.vstack(vertices), np.vstack(faces), label=label,
                                vertex_fields={"pair": np.concatenate(vpair)},
                                face_fields={"pair": np.concatenate(fpair)})

    cartilage = joined([patch(0.0, 2.0, 0), patch(10.5, 2.0, 1)], "cartilage")
    bone = joined([patch(0.0, 0.0, 0), patch(10.5, 1.5, 1)], "bone")
    out_c, out_b = distance(ctx, cartilage, bone, method="exact", both=True)
    pair_c = cartilage.vertex_fields["pair"]
    assert ctx.report["pairwise"] is True
    assert np.allclose(out_c.vertex_fields["distance"][pair_c == 0], 2.0)
    assert np.allclose(out_c.vertex_fields["distance"][pair_c == 1], 0.5)
    assert (bone.face_fields["pair"][out_c.vertex_fields["closest_face"]] == pair_c).all()
    # without the pair fields plateau 0's rim finds patch 1
    plain = [m.replace(vertex_fields={}, face_fields={}) for m in (cartilage, bone)]
    whole, _ = distance(ctx, *plain, method="exact", both=True)
    assert (whole.vertex_fields["distance"][pair_c == 0] < 1.9).any()


@pytest.mark.parametrize("direction", ["cartilage_to_bone", "bone_to_cartilage"])
def test_libigl_alone_gives_the_same_distances_exactly(layer, direction, monkeypatch):
    # What a machine without fcpw (Linux aarch64) computes: libigl's float64 face search.
    # It is the minimum to float64 rounding, and fcpw's float32 pick is within its slack.
    cartilage, bone = layer
    measured, other = (cartilage, bone) if direction == "cartilage_to_bone" else (bone, cartilage)
    accelerated = closest_points_on_mesh(measured.vertices, other.vertices, other.faces)
    monkeypatch.setenv(SWITCH, "off")
    alone = closest_points_on_mesh(measured.vertices, other.vertices, other.faces)
    sample = np.random.default_rng(8).choice(measured.n_vertices, 500, replace=False)
    brute = brute_force_distance(measured.vertices[sample], other.vertices, other.faces)
    assert np.abs(alone.distance[sample] - brute).max() < ACCURACY_MM
    assert (alone.distance <= accelerated.distance + 1e-12).all()
    assert (accelerated.distance <= alone.distance + search_slack(other.vertices, alone.distance)).all()


def test_the_two_sides_of_one_closed_solid_are_named(ctx):
    # A segmentation's solid split into its articular and bone sides and given to volume.yaml: trimming
    # and stitching closed the two sides again their own way (the libhip m3 hip 1.3-3.5 % low, or a stop
    # at stitch blaming fill_holes).
    solid = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    solid.vertices[:, 2] *= 0.2  # a lens: a thin layer
    top = solid.faces[solid.triangles_center[:, 2] > 0]
    upper = Mesh.from_arrays(solid.vertices, top, label="cartilage").submesh(np.ones(len(top), bool), step="t")
    under = solid.faces[solid.triangles_center[:, 2] <= 0][:, ::-1]  # normals towards the cartilage
    lower = Mesh.from_arrays(solid.vertices, under, label="bone").submesh(np.ones(len(under), bool), step="t")
    with pytest.raises(KernelError, match="two sides of one closed solid") as refused:
        distance(ctx, upper, lower, method="exact", both=True)
    assert "solid-volume" in refused.value.hint
    # A layer whose cartilage only touches the bone at a few rim points is still measured.
    distance(ctx, upper.replace(vertices=upper.vertices + [0, 0, 0.05], step="lifted"), lower,
             method="exact", both=True)
