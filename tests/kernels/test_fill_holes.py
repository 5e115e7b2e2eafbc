import json

import numpy as np
import pytest
import trimesh

from cartpipe.errors import KernelError
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.topology import edge_report
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.closest_point import closest_points_on_mesh
from cartpipe.geometry.hole_filling import PLANE_FIT, fill_holes
from cartpipe.geometry.hole_filling.polygons import triangle_min_angles
from cartpipe.kernels.fill_holes import fill_holes_kernel
from tests.conftest import REPO, grid_patch, icosphere_mesh

KERNEL_DEFAULTS = {p.name: p.default for p in fill_holes_kernel.kernel_spec.params}


def run_kernel(ctx, mesh, **params):
    return fill_holes_kernel(ctx, mesh, **{**KERNEL_DEFAULTS, **params})


@pytest.fixture(scope="module")
def layer_with_holes(tmp_path_factory):
    """The issue's specimen: a `layer` cartilage scan with 8 holes of 1 to 3 mm radius."""
    folder = tmp_path_factory.mktemp("layer_holes")
    params = SpecimenParams.create("layer", faces=20000, holes=8, hole_radius_range_mm=(1.0, 3.0), seed=1)
    return load_truth(generate_specimen(params, folder))


def load_mesh(truth, which):
    tm = trimesh.load(truth.path(which), process=False)
    return Mesh.from_arrays(tm.vertices, tm.faces, label=which)


@pytest.fixture(scope="module")
def filled_layer(layer_with_holes):
    from cartpipe.context import KernelContext

    ctx = KernelContext(step="test", pipeline_dir=REPO, quiet=True)
    mesh = load_mesh(layer_with_holes, "cartilage")
    return mesh, ctx, run_kernel(ctx, mesh)


def test_every_interior_hole_is_closed_and_only_the_outer_border_stays_open(filled_layer):
    mesh, ctx, (filled, holes_filled, area_added, fallback) = filled_layer
    assert len(boundary_loops(mesh.faces)) == 9
    assert (holes_filled, fallback) == (8, 0)
    assert len(boundary_loops(filled.faces)) == 1
    assert ctx.report["open_loops"][0]["reason"].startswith("outer border")
    assert area_added == pytest.approx(sum(h["added_area_mm2"] for h in ctx.report["holes"]))


def test_filled_mesh_is_an_oriented_manifold(filled_layer):
    _, _, (filled, *_) = filled_layer
    report = edge_report(filled.faces)
    assert report.nonmanifold_edges == 0 and report.inconsistent_edges == 0
    assert report.boundary_edges == len(boundary_loops(filled.faces)[0])


def test_new_vertices_lie_on_the_true_surface_and_area_matches_truth(layer_with_holes, filled_layer):
    mesh, _, (filled, *_) = filled_layer
    new_vertices = filled.vertices[mesh.n_vertices:]
    assert len(new_vertices) > 100
    distance = layer_with_holes.distance_to_true_surface(new_vertices, "cartilage")
    assert np.sqrt(np.mean(distance**2)) < 0.02
    area = triangle_areas(filled.vertices, filled.faces).sum()
    assert area == pytest.approx(layer_with_holes["cartilage_area"], rel=0.002)


def test_patches_meet_the_paper_quality_limits(filled_layer):
    _, ctx, (filled, *_) = filled_layer
    faces = filled.faces
    areas = triangle_areas(filled.vertices, faces)
    angles = triangle_min_angles(filled.vertices, faces)
    for hole in ctx.report["holes"]:
        assert hole["method"] == PLANE_FIT
        in_patch = filled.face_fields["filled_hole"] == hole["hole"]
        assert in_patch.sum() == hole["added_triangles"]
        assert angles[in_patch].min() >= 30.0
        assert areas[in_patch].max() <= 2.0 * hole["border_triangle_area_mm2"]


def test_holes_in_a_noisy_scan_are_filled_close_to_the_true_surface(tmp_path):
    params = SpecimenParams.create("layer", faces=20000, holes=8, noise_mm=0.02, hole_radius_range_mm=(1.0, 3.0),
                                   seed=3)
    truth = load_truth(generate_specimen(params, tmp_path))
    mesh = load_mesh(truth, "bone")
    result = fill_holes(mesh.vertices, mesh.faces)
    assert len(result.holes) == 8
    # The information criterion keeps a low degree on a noisy ring instead of fitting the noise.
    assert max(h["fit_degree"] for h in result.holes) <= 3
    distance = truth.distance_to_true_surface(result.vertices[mesh.n_vertices:], "bone")
    assert np.sqrt(np.mean(distance**2)) < 0.01


def test_hole_in_a_strongly_curved_region_falls_back_to_fairing_and_is_reported(ctx):
    sphere = icosphere_mesh(radius=10.0, subdivisions=4)
    centres = sphere.to_trimesh().triangles_center
    polar = np.degrees(np.arccos(centres[:, 2] / np.linalg.norm(centres, axis=1)))
    # A 110 degree cap is missing: the ring around it folds over any plane.
    opened = sphere.submesh(polar > 110.0)
    filled, holes_filled, area_added, fallback = run_kernel(ctx, opened, keep_border=False)
    assert (holes_filled, fallback) == (1, 1)
    hole = ctx.report["holes"][0]
    assert hole["method"].startswith("fairing") and "folds over" in hole["fallback_reason"]
    assert any("fairing" in w for w in ctx.warnings)
    assert edge_report(filled.faces).is_closed_oriented_manifold
    # Fairing closes the hole smoothly inside the sphere, not through it or far outside.
    radius = np.linalg.norm(filled.vertices[opened.n_vertices:], axis=1)
    assert radius.max() < 10.5 and area_added > 0


def test_moderate_cap_on_a_sphere_is_fitted_by_the_quartic_height_field():
    sphere = icosphere_mesh(radius=10.0, subdivisions=5)
    centres = sphere.to_trimesh().triangles_center
    polar = np.degrees(np.arccos(centres[:, 2] / np.linalg.norm(centres, axis=1)))
    opened = sphere.submesh(polar > 20.0)
    result = fill_holes(opened.vertices, opened.faces, keep_border=False)
    (hole,) = result.holes
    assert hole["method"] == PLANE_FIT and hole["fit_degree"] == 4
    radius = np.linalg.norm(result.vertices[opened.n_vertices:], axis=1)
    assert np.sqrt(np.mean((radius - 10.0) ** 2)) < 0.005


def square_holes(patch, holes):
    """``patch`` without the faces whose centres lie in the given (x, y, half-width) squares."""
    centres = patch.to_trimesh().triangles_center
    inside = np.zeros(patch.n_faces, dtype=bool)
    for x, y, half in holes:
        inside |= (np.abs(centres[:, 0] - x) < half) & (np.abs(centres[:, 1] - y) < half)
    return patch.submesh(~inside)


def test_outer_border_of_each_component_stays_open_and_limits_keep_big_holes_open():
    # A 2x2-cell and a 4x4-cell hole (8 and 16 edges) in each of two separate patches.
    patch = square_holes(grid_patch(n=12, size=12.0), [(3.0, 3.0, 1.0), (8.0, 8.0, 2.0)])
    two = Mesh.from_arrays(np.vstack([patch.vertices, patch.vertices + [20.0, 0.0, 0.0]]),
                           np.vstack([patch.faces, patch.faces + patch.n_vertices]))
    everything = fill_holes(two.vertices, two.faces)
    assert sorted(h["boundary_edges"] for h in everything.holes) == [8, 8, 16, 16]
    assert [loop["boundary_edges"] for loop in everything.open_loops] == [48, 48]
    for limited in (fill_holes(two.vertices, two.faces, max_edges=10),
                    fill_holes(two.vertices, two.faces, max_perimeter_mm=10.0)):
        assert sorted(h["boundary_edges"] for h in limited.holes) == [8, 8]
        assert sorted(loop["boundary_edges"] for loop in limited.open_loops) == [16, 16, 48, 48]
        assert sum("max_" in loop["reason"] for loop in limited.open_loops) == 2
    closed_everything = fill_holes(two.vertices, two.faces, keep_border=False)
    assert len(closed_everything.holes) == 6 and not closed_everything.open_loops


def test_a_loop_through_a_pinch_vertex_stays_open_and_is_reported():
    patch = square_holes(grid_patch(n=10, size=10.0), [(7.0, 7.0, 1.0)])
    faces = patch.faces
    # Two inner triangles sharing only a vertex: the border walks through it twice (a figure 8).
    first = int(np.argmin(np.linalg.norm(patch.to_trimesh().triangles_center - [3.3, 3.6, 0.0], axis=1)))
    second = [len(set(faces[first]) & set(face)) == 1 for face in faces].index(True)
    opened = patch.submesh(~np.isin(np.arange(len(faces)), [first, second]))
    result = fill_holes(opened.vertices, opened.faces)
    assert [h["boundary_edges"] for h in result.holes] == [8]
    assert sum("pinch" in loop["reason"] for loop in result.open_loops) == 1
    report = edge_report(result.faces)
    assert report.nonmanifold_edges == 0 and report.inconsistent_edges == 0


def test_fields_are_carried_and_patch_faces_are_marked(ctx):
    opened = square_holes(grid_patch(n=10, size=10.0), [(5.0, 5.0, 2.0)])
    opened = opened.with_fields(vertex={"height": np.arange(opened.n_vertices, dtype=float)},
                                face={"region": np.ones(opened.n_faces, dtype=np.int64)})
    filled, holes_filled, _, _ = run_kernel(ctx, opened)
    assert holes_filled == 1 and filled.label == opened.label
    assert filled.n_vertices > opened.n_vertices
    assert np.isnan(filled.vertex_fields["height"][opened.n_vertices:]).all()
    assert np.array_equal(filled.vertex_fields["height"][:opened.n_vertices], opened.vertex_fields["height"])
    marked = filled.face_fields["filled_hole"]
    assert np.all(marked[:opened.n_faces] == -1) and np.all(marked[opened.n_faces:] == 0)
    assert np.all(filled.face_fields["region"][opened.n_faces:] == 0)
    assert len(ctx.report["holes"]) == 1 and ctx.report["boundary_loops_after"] == 1
    assert json.loads(json.dumps(ctx.report))["holes"][0]["method"] == PLANE_FIT


def test_non_manifold_input_is_refused_with_a_hint(ctx):
    patch = grid_patch(n=3)
    a, _, c = patch.faces[0]
    # A third face on the grid's interior diagonal (a, c).
    broken = Mesh.from_arrays(np.vstack([patch.vertices, [[0.5, 0.5, 1.0]]]),
                              np.vstack([patch.faces, [[a, c, patch.n_vertices]]]))
    with pytest.raises(KernelError, match="non-manifold") as error:
        run_kernel(ctx, broken)
    assert "`repair`" in error.value.hint


def test_clean_pipeline_end_to_end(cli, layer_with_holes, tmp_path):
    out = tmp_path / "out"
    document = cli("run", REPO / "pipelines" / "clean.yaml", layer_with_holes.path("cartilage"), "--out", out,
                   "--json", "--quiet", check_json=True)
    results = {name: value["value"] for name, value in document["results"].items()}
    assert results["holes_filled"] == 8 and results["holes_fallback"] == 0
    assert results["denoise_area_change"] == 0.0
    assert results["area_after"] == pytest.approx(results["area_before"] + results["hole_area_added"], rel=1e-9)
    fill_step = next(step for step in document["steps"] if step["kernel"] == "fill_holes")
    assert len(fill_step["report"]["holes"]) == 8
    cleaned = trimesh.load(out / "cleaned.ply", process=False)
    assert len(boundary_loops(np.asarray(cleaned.faces))) == 1


def test_holes_punched_into_a_real_patella_cartilage_are_restored(real_data):
    scan = trimesh.load(real_data / "knee-lenhart2015" / "lenhart2015-R-patella-cartilage.stl")
    original = Mesh.from_arrays(scan.vertices * 1000.0, scan.faces)  # the knee set is in metres
    centres = original.to_trimesh().triangles_center
    border = boundary_loops(original.faces)[0]
    # Three 2.5 mm holes, 8 mm clear of the border and of each other.
    clearance = np.min(np.linalg.norm(centres[:, None, :] - original.vertices[border][None, :, :], axis=2), axis=1)
    rng = np.random.default_rng(9)
    picks = []
    for candidate in rng.permutation(np.flatnonzero(clearance > 8.0)):
        if all(np.linalg.norm(centres[candidate] - centres[p]) > 8.0 for p in picks):
            picks.append(candidate)
        if len(picks) == 3:
            break
    punched = np.zeros(original.n_faces, dtype=bool)
    for pick in picks:
        punched |= np.linalg.norm(centres - centres[pick], axis=1) < 2.5
    opened = original.submesh(~punched)
    result = fill_holes(opened.vertices, opened.faces)
    assert len(result.holes) == 3 and all(h["method"] == PLANE_FIT for h in result.holes)
    area = triangle_areas(result.vertices, result.faces).sum()
    assert area == pytest.approx(original.to_trimesh().area, rel=0.002)
    found = closest_points_on_mesh(result.vertices[opened.n_vertices:], original.vertices, original.faces)
    assert np.sqrt(np.mean(found.distance**2)) < 0.05


def test_a_hole_larger_than_a_scan_gap_is_warned_about(ctx):
    # A 10 mm full-thickness lesion cut out of the Lenhart tibia's cartilage scan was filled and
    # measured as cartilage (volume 2421 for 2145 mm^3) with no word. Here: a 4 mm (16 mm^2) and a
    # 2 mm (4 mm^2) square hole in a 12 mm patch.
    patch = square_holes(grid_patch(n=24, size=12.0), [(3.0, 3.0, 1.0), (8.0, 8.0, 2.0)])
    ctx.warnings.clear()
    _, count, area, _ = run_kernel(ctx, patch)
    assert count == 2 and area == pytest.approx(20.0, rel=1e-6)
    large = [w for w in ctx.warnings if "larger than" in w]
    assert len(large) == 1 and "1 hole(s) larger than 10 mm^2" in large[0]
    assert "16 mm^2" in large[0] and "lesion" in large[0]
    ctx.warnings.clear()
    run_kernel(ctx, patch, warn_area_mm2=20.0)
    run_kernel(ctx, patch, warn_area_mm2=0.0)
    assert not any("larger than" in w for w in ctx.warnings)
