import numpy as np
import pytest
import trimesh

from cartpipe.errors import KernelError
from cartpipe.geometry.solid_thickness import CATEGORY_NAMES, SAMPLE, solid_thickness_along_normals
from cartpipe.meshio import read_mesh
from cartpipe.values import Mesh
from cartpipe.geometry.topology import boundary_edge_mask, boundary_vertex_mask, directed_edges, edge_report
from cartpipe.geometry.facing import bone_facing_faces
from cartpipe.kernels.split_solid import split_solid
from cartpipe.geometry.vertex_geometry import vertex_normals
from cartpipe.kernels.thickness import thickness
from tests.conftest import icosphere_mesh
from tests.kernels.test_thickness import DEFAULTS as THICKNESS_DEFAULTS

BONE_RADIUS = 20.0


def cartilage_thickness(points):
    """1.5 mm at the pole, 0.5 mm at the rim (z = 12 on the 20 mm sphere)."""
    z = points[:, 2] / np.linalg.norm(points, axis=1)
    return 0.5 + (z - 0.6) / 0.4


def layer_solid(gap=0.0):
    """Closed cartilage solid on a sphere cap of the bone: inner cap, outer offset cap, rim wall.

    Returns the solid and the number of its inner (bone-facing) faces, which come first.
    """
    bone = icosphere_mesh(radius=BONE_RADIUS, subdivisions=4, label="bone")
    cap = bone.submesh(bone.vertices[bone.faces].mean(axis=1)[:, 2] > 0.6 * BONE_RADIUS)
    radial = cap.vertices / np.linalg.norm(cap.vertices, axis=1)[:, None]
    inner = cap.vertices + gap * radial
    outer = cap.vertices + (gap + cartilage_thickness(cap.vertices))[:, None] * radial
    n = cap.n_vertices
    edges = directed_edges(cap.faces)[boundary_edge_mask(cap.faces)]  # a -> b on the outer cap
    a, b = edges[:, 0] + n, edges[:, 1] + n
    wall = np.concatenate([np.column_stack([b, a, a - n]), np.column_stack([b, a - n, b - n])])
    faces = np.concatenate([cap.faces[:, ::-1], cap.faces + n, wall])
    solid = Mesh.from_arrays(np.vstack([inner, outer]), faces, label="solid")
    assert edge_report(solid.faces).is_closed_oriented_manifold
    return solid, bone, cap.n_faces


def test_bone_facing_faces_are_exactly_the_inner_cap():
    solid, bone, n_inner = layer_solid()
    facing = bone_facing_faces(solid.vertices, solid.faces, bone.vertices, bone.faces)
    assert facing[:n_inner].all() and not facing[n_inner:].any()


def test_a_gap_below_max_gap_is_still_bone_facing():
    solid, bone, n_inner = layer_solid(gap=0.3)
    facing = bone_facing_faces(solid.vertices, solid.faces, bone.vertices, bone.faces, tolerance=0.1, max_gap=0.5)
    assert facing[:n_inner].all() and not facing[n_inner:].any()
    too_far = bone_facing_faces(solid.vertices, solid.faces, bone.vertices, bone.faces, tolerance=0.1, max_gap=0.1)
    assert not too_far.any()


def test_split_feeds_thickness_with_the_true_thickness(ctx):
    solid, bone, n_inner = layer_solid()
    cartilage, subchondral = split_solid(ctx, solid, bone, tolerance_mm=0.1, max_gap_mm=0.5)
    assert cartilage.label == "cartilage" and subchondral.label == "bone"
    assert subchondral.n_faces == n_inner and cartilage.n_faces == solid.n_faces - n_inner
    assert edge_report(cartilage.faces).boundary_edges > 0  # open articular surface
    # The bone-facing surface now points out of the bone, towards the cartilage.
    normals = vertex_normals(subchondral.vertices, subchondral.faces)
    assert ((normals * subchondral.vertices).sum(axis=1) > 0).all()
    assert ctx.report["bone_facing_components"] == 1 and ctx.report["articular_components"] == 1
    _, measured, miss_percent, _ = thickness(ctx, cartilage, subchondral, **THICKNESS_DEFAULTS)
    values = measured.vertex_fields["thickness"]
    interior = subchondral.vertices[:, 2] > 0.65 * BONE_RADIUS
    assert np.allclose(values[interior], cartilage_thickness(subchondral.vertices[interior]), atol=0.02)
    # The border of the bone-facing surface is also the articular surface's: those rays start on their
    # own target and are misses (NaN), never the 0 mm the old code reported.
    border = boundary_vertex_mask(subchondral.faces, subchondral.n_vertices)
    assert np.isnan(values[border]).all() and np.isfinite(values[~border]).all()
    assert ctx.report["starts_on_cartilage"] == border.sum()
    assert miss_percent == pytest.approx(100.0 * border.sum() / subchondral.n_vertices)


def test_closed_solid_is_measured_from_the_bone_under_its_footprint(ctx):
    solid, bone, _ = layer_solid()
    kept, measured, miss_percent, rays = thickness(ctx, solid, bone, **THICKNESS_DEFAULTS)
    assert kept is solid and measured.label == "bone"
    values = measured.vertex_fields["thickness"]
    valid = np.isfinite(values)
    # From the bone along its (radial) normal: the analytic thickness, rim included, never 0.
    assert np.allclose(values[valid], cartilage_thickness(measured.vertices[valid]), atol=0.02)
    assert values[valid].min() > 0.45 and rays == measured.n_vertices
    # Every bone vertex of the solid's footprint is a ray; the rest of the sphere is outside it.
    categories = ctx.report["rays_by_category"]
    assert categories["outside_footprint"] == bone.n_vertices - rays
    assert ctx.report["misses"] == rays - categories["sample"] == rays - valid.sum()
    # The misses are the rays along the rim's wall (the outermost ring of the bone cap), nothing inside.
    rim = measured.vertices[:, 2] / BONE_RADIUS < 0.62
    assert not np.isnan(values[~rim]).any() and miss_percent == pytest.approx(100.0 * (~valid).sum() / rays)


def test_a_gap_is_not_counted_as_cartilage(ctx):
    solid, bone, _ = layer_solid(gap=0.3)
    _, measured, _, _ = thickness(ctx, solid, bone, **THICKNESS_DEFAULTS)
    values = measured.vertex_fields["thickness"]
    valid = np.isfinite(values)
    assert valid.sum() > 0.9 * measured.n_vertices
    assert np.allclose(values[valid], cartilage_thickness(measured.vertices[valid]), atol=0.02)


def frustum_slab(half_width, height, wall_deg):
    """A closed slab on z = 0 whose side walls rise at ``wall_deg`` from the bone plane."""
    inset = height / np.tan(np.radians(wall_deg))
    bottom = [[x, y, 0.0] for x in (-half_width, half_width) for y in (-half_width, half_width)]
    top = [[x, y, height] for x in (-half_width + inset, half_width - inset)
           for y in (-half_width + inset, half_width - inset)]
    return trimesh.convex.convex_hull(np.array(bottom + top))


def test_rays_leaving_through_the_side_wall_are_misses():
    # Rays along the bone normal (+z) from 0.3 mm inside the rim of a 2 mm slab. A steep wall (70 degrees)
    # is the solid's side: the ray leaves through it after 0.3 tan 70 = 0.82 mm, a chord of the rim, so NaN.
    # A gentle taper (20 degrees) is articular surface thinning towards the rim: 0.3 tan 20 = 0.11 mm is a sample.
    up = np.array([[0.0, 0.0, 1.0]])
    steep = frustum_slab(5.0, 2.0, 70.0)
    result = solid_thickness_along_normals(np.array([[4.7, 0.0, 0.0]]), up, steep.vertices, steep.faces)
    assert CATEGORY_NAMES[result.category[0]] == "side_wall" and np.isnan(result.thickness[0])
    gentle = frustum_slab(15.0, 2.0, 20.0)
    result = solid_thickness_along_normals(np.array([[14.7, 0.0, 0.0]]), up, gentle.vertices, gentle.faces)
    assert result.category[0] == SAMPLE and result.thickness[0] == pytest.approx(0.3 * np.tan(np.radians(20.0)))


def test_a_bone_vertex_on_the_articular_surface_is_outside_the_footprint():
    # Where the cartilage ends on the bone the bone vertex lies on the articular surface: no thickness, not 0.
    gentle = frustum_slab(15.0, 2.0, 20.0)
    result = solid_thickness_along_normals(np.array([[15.0, 0.0, 0.0], [20.0, 0.0, 0.0]]),
                                           np.array([[0.0, 0.0, 1.0]] * 2), gentle.vertices, gentle.faces)
    assert [CATEGORY_NAMES[c] for c in result.category] == ["outside_footprint"] * 2


def test_an_inside_out_solid_is_reoriented(ctx):
    solid, bone, n_inner = layer_solid()
    inverted = solid.replace(vertices=solid.vertices, faces=solid.faces[:, ::-1])
    cartilage, subchondral = split_solid(ctx, inverted, bone, tolerance_mm=0.1, max_gap_mm=0.5)
    assert subchondral.n_faces == n_inner and ctx.report["solid_reoriented"] is True


def _two_solids(shift=(100.0, 0.0, 0.0), second_bone=True, reverse_second=False):
    """Two layer solids side by side (two compartments segmented apart), over one bone file of one or two spheres."""
    solid, bone, _ = layer_solid()
    second = solid.faces[:, ::-1] if reverse_second else solid.faces
    both = Mesh.from_arrays(np.vstack([solid.vertices, solid.vertices + shift]),
                            np.vstack([solid.faces, second + solid.n_vertices]), label="solid")
    if second_bone:
        bone = Mesh.from_arrays(np.vstack([bone.vertices, bone.vertices + shift]),
                                np.vstack([bone.faces, bone.faces + bone.n_vertices]), label="bone")
    return solid, both, bone


def test_a_solid_of_two_parts_is_measured_part_by_part(ctx, tmp_path):
    from cartpipe.context import KernelContext
    from cartpipe.kernels.thickness_stats import thickness_stats

    single, both, bone = _two_solids()
    one_bone = bone.submesh(np.arange(bone.n_faces) < bone.n_faces // 2)
    _, alone, _, alone_rays = thickness(KernelContext(step="one", pipeline_dir=tmp_path, quiet=True), single,
                                        one_bone, **THICKNESS_DEFAULTS)
    _, measured, _, rays = thickness(ctx, both, bone, **THICKNESS_DEFAULTS)
    assert ctx.report["solid_parts"] == 2 and not ctx.warnings
    # Rim rays along this coarse solid's wall change category with the frame of the larger box (float32
    # in Embree, the perturbation scale in libigl's tracer): a few of about a thousand samples.
    assert abs(ctx.report["rays_by_category"]["sample"] - 2 * np.isfinite(alone.vertex_fields["thickness"]).sum()) <= 12
    # The same bone vertex in both maps (the second part's moved back): the same thickness.
    from scipy.spatial import cKDTree

    points = measured.vertices - np.where(measured.vertices[:, :1] > 50.0, [100.0, 0.0, 0.0], 0.0)
    distance, index = cKDTree(alone.vertices).query(points)
    found = distance < 1e-9
    values, expected = measured.vertex_fields["thickness"][found], alone.vertex_fields["thickness"][index[found]]
    same = np.isfinite(values) & np.isfinite(expected)
    assert np.allclose(values[same], expected[same], atol=1e-6)
    # Only rays along this coarse solid's rim wall (it runs along them) change category with the
    # float32 rounding of the other frame: nowhere inside the rim.
    differ = np.isfinite(values) != np.isfinite(expected)
    assert (points[found][differ, 2] / BONE_RADIUS < 0.62).all() and differ.sum() <= 20
    assert (points[~found, 2] / BONE_RADIUS < 0.62).all()
    # Each bone face knows the part it measures: thickness_stats reports both parts.
    assert set(np.unique(measured.face_fields["pair"])) == {0, 1}
    thickness_stats(ctx, measured, field="thickness", weighting="area")
    parts = ctx.report["parts"]
    assert sorted(parts) == ["1", "2"]
    assert parts["1"]["mean"] == pytest.approx(parts["2"]["mean"], rel=0.01)  # the same solid, but for a few rim rays
    assert parts["1"]["mean"] == pytest.approx(np.nanmean(expected), rel=0.05)


def test_a_part_wound_inwards_is_reversed_on_its_own(ctx):
    _, both, bone = _two_solids()
    _, right, _, rays = thickness(ctx, both, bone, **THICKNESS_DEFAULTS)
    _, reversed_part, _, reversed_rays = thickness(ctx, _two_solids(reverse_second=True)[1], bone, **THICKNESS_DEFAULTS)
    assert reversed_rays == rays
    assert np.allclose(reversed_part.vertex_fields["thickness"], right.vertex_fields["thickness"], equal_nan=True)
    assert any("wound inwards" in w for w in ctx.warnings)


def test_a_solid_part_with_no_bone_under_it_is_named(ctx):
    single, both, bone = _two_solids(second_bone=False)
    _, measured, _, rays = thickness(ctx, both, bone, **THICKNESS_DEFAULTS)
    assert any("solid part 2 of 2" in w and "no bone vertex" in w for w in ctx.warnings)
    samples = ctx.report["rays_by_category"]["sample"]
    thickness(ctx, single, bone, **THICKNESS_DEFAULTS)
    # The part alone under its bone: the same samples (a few rim rays along the wall of this coarse
    # solid change category with the float32 frame of the larger bounding box).
    assert samples == ctx.report["rays_by_category"]["sample"] and abs(rays - ctx.report["rays"]) <= 10


def test_the_shipped_mri_pipeline_measures_every_compartment(tmp_path, cli):
    single, both, bone = _two_solids()
    for name, mesh in (("one_cart.ply", single), ("two_cart.ply", both), ("bone.ply", bone)):
        trimesh.Trimesh(mesh.vertices, mesh.faces).export(tmp_path / name)
    one = cli("run", "mri-thickness", f"cartilage={tmp_path / 'one_cart.ply'}", f"bone={tmp_path / 'bone.ply'}",
              "--json", check_json=True)
    two = cli("run", "mri-thickness", f"cartilage={tmp_path / 'two_cart.ply'}", f"bone={tmp_path / 'bone.ply'}",
              "--json", check_json=True)
    def samples(document):
        results = document["results"]
        return round(results["thickness_rays"]["value"] * (1 - results["thickness_miss_fraction"]["value"] / 100))

    # Both compartments (largest_component kept one: half the samples); a rim ray or two along the
    # wall of this coarse solid changes category with the float32 frame of the larger bounding box.
    assert abs(samples(two) - 2 * samples(one)) <= 4
    assert two["results"]["thickness_median"]["value"] == pytest.approx(one["results"]["thickness_median"]["value"], abs=0.01)
    assert not any("dropped" in w for w in two.get("warnings", []))


def test_open_or_unrelated_meshes_are_refused(ctx):
    solid, bone, _ = layer_solid()
    with pytest.raises(KernelError, match="not a closed"):
        split_solid(ctx, solid.submesh(np.arange(solid.n_faces) > 0), bone, tolerance_mm=0.1, max_gap_mm=0.5)
    far = solid.replace(vertices=solid.vertices + [100.0, 0, 0], faces=solid.faces)
    with pytest.raises(KernelError, match="no face of 'solid'"):
        split_solid(ctx, far, bone, tolerance_mm=0.1, max_gap_mm=0.5)


def test_real_hip_cartilage_splits_in_two_halves(real_data, ctx):
    folder = real_data / "hip-libhip-m3"
    solid = Mesh.from_arrays(*read_mesh(folder / "m3_cg_jnt_rhip_fc_wo_gap.stl"), label="solid")
    femur = Mesh.from_arrays(*read_mesh(folder / "m3_rfemur_mm.stl"), label="bone")
    cartilage, subchondral = split_solid(ctx, solid, femur, tolerance_mm=0.1, max_gap_mm=0.5)
    report = dict(ctx.report)
    assert 0.4 < report["bone_facing_area_mm2"] / (report["bone_facing_area_mm2"] + report["articular_area_mm2"]) < 0.6
    assert report["bone_facing_components"] == 1 and report["articular_components"] == 1
    _, measured, miss_percent, _ = thickness(ctx, cartilage, subchondral, **THICKNESS_DEFAULTS)
    assert 0.5 < np.nanmedian(measured.vertex_fields["thickness"]) < 1.5 and miss_percent < 5


def test_mri_style_pipeline_end_to_end(tmp_path, cli):
    solid, bone, _ = layer_solid()
    trimesh.Trimesh(solid.vertices, solid.faces).export(tmp_path / "cartilage_solid.ply")
    trimesh.Trimesh(bone.vertices, bone.faces).export(tmp_path / "bone.ply")
    pipeline = tmp_path / "mri-thickness.yaml"
    pipeline.write_text(
        "name: mri-thickness-test\ndescription: split a closed solid, then map its thickness\n"
        "inputs:\n  cartilage: {description: closed solid, glob: '*cart*'}\n  bone: {description: bone, glob: '*bone*'}\n"
        "steps:\n  - load: {path: '${cartilage}'}\n  - load: {path: '${bone}'}\n  - thickness\n"
        "  - thickness_stats\n  - render_map: {path: thickness.png}\n  - save: {path: bone_thickness.ply}\n"
        "results: [thickness_median, thickness_min, thickness_max, thickness_miss_fraction]\n")
    out = tmp_path / "out"
    document = cli("run", pipeline, tmp_path / "cartilage_solid.ply", tmp_path / "bone.ply", "--out", out, "--json",
                   check_json=True)
    results = document["results"]
    assert results["thickness_max"]["value"] == pytest.approx(1.5, abs=0.05)
    assert results["thickness_min"]["value"] > 0.45  # the rim is 0.5 mm thick: no border artefact reaches the min
    assert results["thickness_miss_fraction"]["value"] < 15  # rays along the rim wall of this coarse solid (82 of 537)
    assert (out / "thickness.png").stat().st_size > 10_000
    header = (out / "bone_thickness.ply").read_bytes()[:2000]
    assert b"property double thickness" in header


def test_facing_rule_at_scale_is_steadier_on_a_noisy_solid():
    # contact's facing rule (split_solid's too) on a noisy thin slab: normals at 1 mm disagree with the clean
    # slab's facing side on fewer faces than each face's own normal does.
    from cartpipe.geometry.facing import facing_faces
    from tests.kernels.test_contact import overlapped_thin_slab

    a, b = overlapped_thin_slab()
    noisy = b.vertices + np.random.default_rng(1).normal(0.0, 0.02, b.vertices.shape)
    clean = facing_faces(b.vertices, b.faces, a.vertices, a.faces, behind=1.0, max_gap=1.0)
    disagree = {radius: int((facing_faces(noisy, b.faces, a.vertices, a.faces, behind=1.0, max_gap=1.0,
                                          normal_radius_mm=radius) != clean).sum()) for radius in (0.0, 1.0)}
    assert disagree[1.0] < disagree[0.0] and disagree[1.0] <= 0.01 * clean.sum()


def test_a_closed_solid_is_not_measured_from_its_own_vertices_or_by_nearest_point(ctx):
    solid, bone, _ = layer_solid()
    for params in ({"from": "cartilage"}, {"method": "nearest"}):
        with pytest.raises(KernelError, match="closed solid") as error:
            thickness(ctx, solid, bone, **{**THICKNESS_DEFAULTS, **params})
        assert "split_solid" in error.value.hint


def test_a_bone_deep_inside_the_solid_is_refused(ctx):
    # The bone sphere grown by 0.8 mm: it runs through the cartilage solid instead of under it.
    solid, bone, _ = layer_solid()
    grown = Mesh.from_arrays(bone.vertices * (1 + 0.8 / BONE_RADIUS), bone.faces, label="bone")
    with pytest.raises(KernelError, match="interpenetrate") as error:
        thickness(ctx, solid, grown, **THICKNESS_DEFAULTS)
    assert "registration" in error.value.hint
