import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from cartpipe.errors import KernelError
from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster
from cartpipe.geometry.topology import boundary_vertex_mask
from cartpipe.geometry.vertex_geometry import vertex_areas, vertex_normals
from cartpipe.geometry.thickness import nearest_thickness, normal_ray_thickness, repeated_directed_edges
from cartpipe.kernels.thickness import thickness
from cartpipe.stats.field_statistics import field_statistics
from tests.conftest import REPO, grid_patch, icosphere_mesh

DEFAULTS = {"from": "bone", "method": "ray", "max_mm": 10.0, "normals": "as_is", "normal_radius_mm": 1.0,
            "positions": "auto", "max_gap_mm": 0.5, "wall_angle_deg": 60.0}


def run(ctx, cartilage, bone, **params):
    return thickness(ctx, cartilage, bone, **{**DEFAULTS, **params})


def flipped(mesh, face_mask=None):
    faces = mesh.faces.copy()
    mask = np.ones(len(faces), dtype=bool) if face_mask is None else face_mask
    faces[mask] = faces[mask, ::-1]
    return mesh.replace(vertices=mesh.vertices, faces=faces)


def cartilage_over(size, z, n=6):
    """A flat cartilage patch at height z reaching 1 mm past [0, size]^2 (rays never graze its border)."""
    patch = grid_patch(n=n, size=size + 2.0, z=z, label="cartilage")
    return patch.replace(vertices=patch.vertices - [1.0, 1.0, 0.0], faces=patch.faces)


def sphere_cap(radius, min_z_fraction=0.5, subdivisions=4, label="cap"):
    sphere = icosphere_mesh(radius=radius, subdivisions=subdivisions)
    keep = sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > min_z_fraction * radius
    return sphere.submesh(keep).replace(label=label)


@pytest.fixture(scope="module")
def layer(tmp_path_factory):
    """A synthetic layer specimen with its analytic thickness field."""
    folder = generate_specimen(SpecimenParams.create("layer", faces=60000, seed=3),
                               tmp_path_factory.mktemp("layer"))
    cartilage = Mesh.from_arrays(*read_mesh(folder / "cartilage.ply"), label="cartilage")
    bone = Mesh.from_arrays(*read_mesh(folder / "bone.ply"), label="bone")
    return cartilage, bone, load_truth(folder)


def test_area_weighted_normals_of_a_sphere_are_radial():
    sphere = icosphere_mesh(radius=5, subdivisions=3)
    normals = vertex_normals(sphere.vertices, sphere.faces)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1)[:, None]
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.degrees(np.arccos(np.clip((normals * radial).sum(axis=1), -1, 1))).max() < 1.0


def test_flat_layer_gives_the_offset_everywhere(ctx):
    bone = grid_patch(n=8, size=10.0, z=0.0, label="bone")
    cartilage = cartilage_over(10.0, 2.5, n=5)
    cartilage_out, bone_out, miss_percent, rays = run(ctx, cartilage, bone)
    assert cartilage_out is cartilage and "thickness" not in cartilage_out.vertex_fields
    assert np.allclose(bone_out.vertex_fields["thickness"], 2.5, atol=1e-12)
    assert miss_percent == 0.0 and rays == bone.n_vertices


def test_normal_ray_thickness_matches_the_analytic_layer_away_from_the_rim(layer):
    cartilage, bone, truth = layer
    result = normal_ray_thickness(bone.vertices, bone.faces, cartilage.vertices, cartilage.faces)
    true = truth.thickness_at(bone.vertices)
    rim = cartilage.vertices[boundary_vertex_mask(cartilage.faces, cartilage.n_vertices)]
    interior = np.isfinite(true) & (cKDTree(rim).query(bone.vertices)[0] > 1.0)
    error = np.abs(result.thickness[interior] - true[interior])
    assert np.isfinite(error).all()
    assert np.median(error) < 0.01 and np.percentile(error, 99) < 0.05


def test_layer_statistics_match_the_truth_within_one_percent(layer, ctx):
    cartilage, bone, truth = layer
    _, measured, miss_percent, _ = run(ctx, cartilage, bone)
    stats = field_statistics(measured.vertex_fields["thickness"], vertex_areas(bone.vertices, bone.faces))
    assert stats["area_weighted_mean"] == pytest.approx(truth["mean_normal_thickness_area_weighted"], rel=0.01)
    # Positions at scale average one-sidedly at the rim, where the 0.05 mm minimum lies: within 3 micrometres.
    assert stats["min"] == pytest.approx(truth["thickness_min"], abs=0.003)
    assert stats["max"] == pytest.approx(truth["thickness_max"], rel=0.01)
    assert stats["cov"] == pytest.approx(truth["thickness_cov"], rel=0.01)
    assert miss_percent < 1.0


def test_misses_are_nan_and_counted_never_zero(ctx):
    # The bone extends 5 mm past the cartilage on one side: those vertices have nothing above them.
    bone = grid_patch(n=15, size=15.0, z=0.0, label="bone")
    cartilage = cartilage_over(9.5, 1.0, n=10)
    _, measured, miss_percent, rays = run(ctx, cartilage, bone)
    values = measured.vertex_fields["thickness"]
    outside = (bone.vertices[:, :2] > 10.5).any(axis=1)
    assert np.isnan(values[outside]).all() and np.allclose(values[~outside], 1.0)
    # Nothing above or below them: outside the cartilage footprint, so not rays of the map.
    assert miss_percent == 0.0 and rays == bone.n_vertices - outside.sum()
    assert ctx.report["outside_footprint"] == outside.sum() and ctx.report["misses"] == 0
    stats = field_statistics(values, vertex_areas(bone.vertices, bone.faces))
    assert stats["min"] == pytest.approx(1.0) and stats["n_nan"] == outside.sum()


def test_rays_passing_through_the_bone_itself_are_misses(ctx):
    # A bone shelf at z = 1 over part of the bone at z = 0, cartilage at z = 2: rays from under
    # the shelf would cross bone before reaching cartilage.
    lower = grid_patch(n=10, size=10.0, label="bone")
    shelf = grid_patch(n=2, size=3.0, label="bone")
    vertices = np.vstack([lower.vertices, shelf.vertices + [3.5, 3.5, 1.0]])
    bone = Mesh.from_arrays(vertices, np.vstack([lower.faces, shelf.faces + lower.n_vertices]), label="bone")
    _, measured, _, _ = run(ctx, cartilage_over(10.0, 2.0), bone)
    values = measured.vertex_fields["thickness"]
    on_lower = np.arange(bone.n_vertices) < lower.n_vertices
    under = on_lower & (np.abs(vertices[:, :2] - 5.0) < 1.5 - 1e-9).all(axis=1)
    assert np.isnan(values[under]).all() and ctx.report["occluded"] == under.sum()
    assert np.allclose(values[~on_lower], 1.0) and np.allclose(values[on_lower & ~under], 2.0)


def test_hits_beyond_max_mm_are_misses(ctx):
    bone, cartilage = grid_patch(n=4, label="bone"), cartilage_over(10.0, 3.0)
    # Every ray meets the layer beyond max_mm: a layer thicker than any cartilage, or the units.
    with pytest.raises(KernelError, match="meet the cartilage only beyond max_mm = 2.9 mm") as refused:
        run(ctx, cartilage, bone, max_mm=2.9)
    assert "units" in refused.value.hint
    _, measured, miss_percent, _ = run(ctx, cartilage, bone, max_mm=3.1)
    assert miss_percent == 0 and np.allclose(measured.vertex_fields["thickness"], 3.0)


def test_a_thicker_part_beyond_max_mm_is_a_miss_under_the_footprint_not_off_it(ctx):
    # A layer from 1 to 3 mm thick, max_mm 2.5: its thick part went "outside the footprint", so the
    # miss fraction stayed 0 % while the map lost it (a mean of the thin part only).
    bone = grid_patch(n=10, size=10.0, label="bone")
    cartilage = cartilage_over(10.0, 0.0, n=12)
    cartilage = cartilage.replace(vertices=cartilage.vertices + np.c_[0 * cartilage.vertices[:, :2],
                                                                      1.0 + 0.2 * cartilage.vertices[:, 0]])
    _, measured, miss_percent, rays = run(ctx, cartilage, bone, max_mm=2.5)
    thick = 1.0 + 0.2 * bone.vertices[:, 0] > 2.5 + 1e-9
    assert rays == bone.n_vertices and ctx.report["beyond_max_mm"] == thick.sum()
    assert miss_percent == pytest.approx(100 * thick.sum() / bone.n_vertices)
    assert np.isnan(measured.vertex_fields["thickness"][thick]).all()
    assert any("only beyond max_mm = 2.5 mm" in w for w in ctx.warnings)


def test_inverted_bone_is_refused_not_guessed(ctx):
    bone, cartilage = grid_patch(n=6, label="bone"), cartilage_over(10.0, 1.5)
    with pytest.raises(KernelError, match="normals pointing away from the other surface") as error:
        run(ctx, cartilage, flipped(bone))
    assert "normals: flip" in error.value.hint
    _, measured, _, _ = run(ctx, cartilage, flipped(bone), normals="flip")
    assert np.allclose(measured.vertex_fields["thickness"], 1.5)


def test_auto_reverses_only_the_inverted_component(ctx):
    left = grid_patch(n=4, size=4.0, label="bone")
    right = grid_patch(n=4, size=4.0, label="bone")
    right_inverted = flipped(right)
    shifted = right_inverted.vertices + [6.0, 0, 0]
    vertices = np.vstack([left.vertices, shifted])
    faces = np.vstack([left.faces, right_inverted.faces + left.n_vertices])
    bone = Mesh.from_arrays(vertices, faces, label="bone")
    cartilage = cartilage_over(10.0, 0.8)
    _, measured, miss_percent, _ = run(ctx, cartilage, bone, normals="auto")
    assert np.allclose(measured.vertex_fields["thickness"], 0.8) and miss_percent == 0
    assert ctx.report["components_reversed"] == 1
    assert any("1 of 2 components" in w for w in ctx.warnings)


def test_from_cartilage_follows_the_inverted_cartilage_normal(ctx):
    bone = sphere_cap(20.0, label="bone")
    cartilage = sphere_cap(22.0, min_z_fraction=0.6, label="cartilage")
    cartilage_out, bone_out, miss_percent, rays = run(ctx, cartilage, bone, **{"from": "cartilage"})
    assert "thickness" not in bone_out.vertex_fields and rays == cartilage.n_vertices
    # Radial rays between concentric spheres: 2 mm up to the chord sag of the bone facets.
    assert np.allclose(cartilage_out.vertex_fields["thickness"], 2.0, atol=0.05) and miss_percent == 0


def test_nearest_is_never_longer_than_the_ray(ctx):
    bone = grid_patch(n=10, size=10.0, label="bone")
    tilted = grid_patch(n=10, size=10.0, label="cartilage")
    vertices = tilted.vertices.copy()
    vertices[:, 2] = 1.0 + 0.3 * vertices[:, 0]
    cartilage = tilted.replace(vertices=vertices, faces=tilted.faces)
    _, ray, _, _ = run(ctx, cartilage, bone)
    _, nearest, _, _ = run(ctx, cartilage, bone, method="nearest")
    ray_values, nearest_values = ray.vertex_fields["thickness"], nearest.vertex_fields["thickness"]
    both = np.isfinite(ray_values) & np.isfinite(nearest_values)
    assert both.sum() > 50 and (nearest_values[both] <= ray_values[both] + 1e-9).all()
    # On a plane tilted by atan(0.3), the nearest distance is the ray length times its cosine.
    interior = both & (bone.vertices[:, 0] > 2) & (bone.vertices[:, 0] < 8)
    assert np.allclose(nearest_values[interior], ray_values[interior] / np.sqrt(1 + 0.3**2), atol=1e-9)
    assert ctx.report["method"] == "nearest"


def test_nearest_thickness_respects_max_distance():
    patch = grid_patch(n=2, size=1.0)
    distance, face = nearest_thickness(np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 5.0]]), patch.vertices, patch.faces,
                                       max_distance=2.0)
    assert distance[0] == pytest.approx(1.0) and np.isnan(distance[1]) and face[1] == -1 and face[0] >= 0


def test_inconsistent_winding_is_refused(ctx):
    bone = grid_patch(n=6, label="bone")
    mask = np.zeros(bone.n_faces, dtype=bool)
    mask[:3] = True
    assert repeated_directed_edges(flipped(bone, mask).faces, bone.n_vertices) > 0
    assert repeated_directed_edges(bone.faces, bone.n_vertices) == 0
    with pytest.raises(KernelError, match="inconsistent winding"):
        run(ctx, cartilage_over(10.0, 1.0), flipped(bone, mask))


def test_ray_distances_are_exact_far_from_the_origin():
    offset = np.array([850.0, -850.0, -850.0])
    target = grid_patch(n=3, size=30.0, z=0.123456789)
    caster = RayCaster(target.vertices + offset, target.faces)
    origins = np.array([[10.1, 13.7, 0.0], [3.3, 28.9, 0.0]]) + offset
    distance, face = caster.first_hit(origins, np.tile([0.0, 0.0, 1.0], (2, 1)))
    assert np.abs(distance - 0.123456789).max() < 1e-9 and (face >= 0).all()


def test_a_surface_through_the_ray_origin_is_hit_at_zero():
    target = grid_patch(n=2, size=2.0)
    caster = RayCaster(target.vertices, target.faces)
    distance, _ = caster.first_hit(np.array([[0.5, 0.7, 0.0], [0.5, 0.7, 0.5 * ORIGIN_BACKOFF_MM]]),
                                   np.tile([0.0, 0.0, 1.0], (2, 1)))
    assert distance.tolist() == [0.0, 0.0]


def test_pipeline_run_end_to_end(layer, tmp_path, cli):
    cartilage, bone, truth = layer
    pipeline = tmp_path / "thickness.yaml"
    pipeline.write_text(
        "name: thickness-test\ndescription: thickness map of a synthetic layer\n"
        "inputs:\n  cartilage: {description: cartilage, glob: '*cart*'}\n  bone: {description: bone, glob: '*bone*'}\n"
        "steps:\n  - load: {path: '${cartilage}'}\n  - load: {path: '${bone}'}\n  - thickness\n"
        "  - thickness_stats\n"
        "results: [thickness_area_weighted_mean, thickness_miss_fraction, thickness_rays]\n")
    document = cli("run", pipeline, truth.path("cartilage"), truth.path("bone"), "--json", check_json=True)
    results = document["results"]
    assert results["thickness_area_weighted_mean"]["value"] == pytest.approx(
        truth["mean_normal_thickness_area_weighted"], rel=0.01)
    assert results["thickness_rays"] == {"value": bone.n_vertices, "unit": "count"}
    assert results["thickness_miss_fraction"]["unit"] == "%"


def test_real_patella_median_thickness_is_about_two_mm(real_data, ctx):
    folder = real_data / "knee-lenhart2015"

    def load(name, label):
        vertices, faces = read_mesh(folder / name)
        return Mesh.from_arrays(vertices * 1000.0, faces, label=label)

    cartilage = load("lenhart2015-R-patella-cartilage.stl", "cartilage")
    bone = load("lenhart2015-R-patella-bone.stl", "bone")
    _, from_bone, bone_misses, _ = run(ctx, cartilage, bone)
    outside = ctx.report["outside_footprint"]
    measured, _, cartilage_misses, _ = run(ctx, cartilage, bone, **{"from": "cartilage"})
    for mesh in (from_bone, measured):
        assert 1.8 < np.nanmedian(mesh.vertex_fields["thickness"]) < 2.4
    # The closed patella has no cartilage over its anterior side: outside the footprint, not misses.
    assert outside > bone.n_vertices / 2 and bone_misses < 5 and cartilage_misses < 5


# --- wrong inputs are named (exit 2), not measured -------------------------------------------------------


def test_identical_surfaces_are_refused(ctx):
    bone = grid_patch(n=8, size=10.0, label="bone")
    with pytest.raises(KernelError, match="same surface"):
        run(ctx, bone.replace(label="cartilage"), bone)


def test_coincident_surfaces_meshed_differently_are_refused(ctx):
    bone = grid_patch(n=8, size=10.0, label="bone")
    with pytest.raises(KernelError, match="lies on the bone"):
        run(ctx, cartilage_over(10.0, 0.0, n=7), bone)


def test_interpenetrating_surfaces_are_refused(ctx):
    # A cartilage plane that dives through the bone plane: behind it over the first ~35 % of the bone.
    bone = grid_patch(n=20, size=10.0, label="bone")
    cartilage = cartilage_over(10.0, 0.0, n=12)
    vertices = cartilage.vertices.copy()
    vertices[:, 2] = 0.3 * (vertices[:, 0] - 3.5)
    cartilage = Mesh.from_arrays(vertices, cartilage.faces, label="cartilage")
    with pytest.raises(KernelError, match="interpenetrate") as error:
        run(ctx, cartilage, bone)
    assert "registration" in error.value.hint


def test_swapped_solid_and_bone_are_refused(ctx):
    from tests.kernels.test_split_solid import layer_solid

    solid, bone, _ = layer_solid()
    with pytest.raises(KernelError, match="look swapped"):
        run(ctx, bone.replace(label="cartilage"), solid.replace(label="bone"))


def test_swapped_inputs_exit_2_through_the_cli(tmp_path, cli):
    from tests.kernels.test_split_solid import layer_solid

    solid, bone, _ = layer_solid()
    trimesh.Trimesh(solid.vertices, solid.faces).export(tmp_path / "solid.ply")
    trimesh.Trimesh(bone.vertices, bone.faces).export(tmp_path / "bone.ply")
    pipeline = REPO / "pipelines" / "mri-thickness.yaml"
    swapped = cli("run", pipeline, f"cartilage={tmp_path / 'bone.ply'}", f"bone={tmp_path / 'solid.ply'}",
                  "--out", tmp_path / "out")
    assert swapped.returncode == 2 and "look swapped" in swapped.stderr
    right = cli("run", pipeline, f"cartilage={tmp_path / 'solid.ply'}", f"bone={tmp_path / 'bone.ply'}",
                "--out", tmp_path / "out2", "--json", check_json=True)
    assert right["results"]["thickness_min"]["value"] > 0.45


def test_noisy_scan_meets_the_normal_scale_targets(tmp_path, ctx):
    # cartpipe synth layer --noise 0.02 at ~0.3 mm spacing (20k faces): p99 per-vertex error <= 3 noise SD,
    # max and p95 within 1 % of the truth; with the raw one-ring normals and positions (radius 0) it fails.
    noise = 0.02
    folder = generate_specimen(SpecimenParams.create("layer", faces=20000, noise_mm=noise), tmp_path / "noisy")
    truth = load_truth(folder)
    cartilage = Mesh.from_arrays(*read_mesh(folder / "cartilage.ply"), label="cartilage")
    bone = Mesh.from_arrays(*read_mesh(folder / "bone.ply"), label="bone")
    true = truth.thickness_at(bone.vertices)

    def errors(**params):
        _, measured, _, _ = run(ctx, cartilage, bone, **params)
        values = measured.vertex_fields["thickness"]
        both = np.isfinite(values) & np.isfinite(true)
        return (np.percentile(np.abs(values - true)[both], 99), values[both].max() / true[both].max() - 1,
                np.percentile(values[both], 95) / np.percentile(true[both], 95) - 1)

    p99, max_error, p95_error = errors()
    assert p99 <= 3 * noise and abs(max_error) <= 0.01 and abs(p95_error) <= 0.01
    tilt = ctx.report["normal_tilt_deg"]
    assert tilt["median"] > 1.0 and tilt["max"] > tilt["p95"] > tilt["median"]
    raw_p99, raw_max_error, _ = errors(normal_radius_mm=0.0)
    assert raw_p99 > 3 * noise and raw_max_error > 0.01


def test_swapped_open_scan_and_closed_bone_are_refused(ctx):
    # The closed bone given as the cartilage, the open cartilage scan as the bone: almost no ray finds a footprint.
    closed_bone = icosphere_mesh(radius=20.0, subdivisions=4, label="cartilage")
    scan = sphere_cap(22.0, min_z_fraction=0.6, label="bone")
    with pytest.raises(KernelError, match="lies under") as error:  # here not a single ray: "no bone vertex lies under"
        run(ctx, closed_bone, scan)
    assert "swapped" in error.value.hint


def test_a_bone_under_a_sliver_of_the_cartilage_is_refused(ctx):
    # The acetabular cartilage measured over the femur, in miniature: the bone covers 4 % of the cartilage.
    bone = grid_patch(n=4, size=2.0, label="bone")
    with pytest.raises(KernelError, match="lies under only"):
        run(ctx, cartilage_over(10.0, 1.0, n=8), bone)


def _height_field(xs, ys, height, label):
    x, y = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.column_stack([x.ravel(), y.ravel(), height(x.ravel())])
    idx = np.arange(x.size).reshape(x.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Mesh.from_arrays(vertices, faces, label=label)


def test_rays_meeting_a_tissue_flap_wall_are_side_wall_misses_not_thickness(ctx):
    # A 1.5 mm layer whose rim rises as a steep flap (79 degrees): the bone vertices beyond the
    # layer's rim see the flap's wall straight above them, up to 9 mm away. Those segments are not
    # cartilage thickness; before the side-wall rule they set thickness_max to ~9 mm.
    ys = np.arange(0.0, 10.01, 0.25)
    cartilage = _height_field(np.arange(0.0, 11.51, 0.25), ys,
                              lambda x: 1.5 + 5.0 * np.clip(x - 10.0, 0.0, None), "cartilage")
    bone = _height_field(np.arange(0.0, 12.01, 0.25), ys, lambda x: np.zeros_like(x), "bone")
    _, measured, miss_percent, _ = run(ctx, cartilage, bone)
    values = measured.vertex_fields["thickness"]
    x = measured.vertices[:, 0]
    # Where the flap starts (its first quarter millimetre) the normals at scale still blend it with
    # the layer, so a ray there may read the foot of the flap.
    assert np.nanmax(values) < 3.0 and np.nanmax(values[x < 10.0]) == pytest.approx(1.5, abs=0.01)
    assert np.all(np.isnan(values[(x > 10.5) & (x < 11.5)]))
    assert ctx.report["side_wall"] > 0 and miss_percent > 0


def test_the_bone_leaves_with_the_face_areas_a_mesh_computes_itself(ctx):
    # The kernel derives them from the cached cross products; later steps (statistics, map) read them.
    bone = grid_patch(n=10, size=4.0, label="bone")
    _, measured, _, _ = run(ctx, cartilage_over(4.0, 1.5), bone)
    from cartpipe.geometry.areas import triangle_areas

    assert np.array_equal(measured.face_areas, triangle_areas(np.asarray(bone.vertices), np.asarray(bone.faces)))
    assert not measured.face_areas.flags.writeable


def test_a_normal_radius_large_against_the_joint_is_warned_about(layer, ctx):
    from cartpipe.kernels._support import NORMAL_RADIUS_SHARE, normal_radius_warning

    cartilage, bone, _ = layer
    # A rat's joint: the same layer at a tenth of the size, with the default radius made for human joints.
    small = [mesh.replace(vertices=mesh.vertices * 0.1, faces=mesh.faces) for mesh in (cartilage, bone)]
    run(ctx, *small)
    assert any("normal_radius_mm = 1 mm" in w and "lower it" in w for w in ctx.warnings)
    ctx.warnings.clear()
    run(ctx, cartilage, bone)
    assert not ctx.warnings
    # Debris does not set the size: a speck far smaller than the radius beside the layer is ignored.
    speck = grid_patch(n=1, size=0.2, z=30.0)
    with_speck = Mesh.from_arrays(np.vstack([cartilage.vertices, speck.vertices]),
                                  np.vstack([cartilage.faces, speck.faces + cartilage.n_vertices]), label="cartilage")
    with_speck.face_labels  # components known (as after drop_debris): the parts' sizes are used
    assert normal_radius_warning(1.0, with_speck, bone) is None
    tiny = Mesh.from_arrays(np.vstack([cartilage.vertices * 0.05, speck.vertices + 100.0]),
                            np.vstack([cartilage.faces, speck.faces + cartilage.n_vertices]), label="cartilage")
    assert normal_radius_warning(1.0, tiny) is None  # components unknown: the whole mesh's box, speck included
    tiny.face_labels
    assert "'cartilage'" in normal_radius_warning(1.0, tiny)  # the substantial part alone is 2 mm across
    size = np.linalg.norm(np.ptp(cartilage.vertices, axis=0))
    assert normal_radius_warning(0.99 * NORMAL_RADIUS_SHARE * size, cartilage) is None
    assert normal_radius_warning(1.01 * NORMAL_RADIUS_SHARE * size, cartilage) is not None
    assert normal_radius_warning(0.0, *small) is None


def test_a_closed_bone_in_two_parts_one_wound_inwards_has_that_part_reversed(ctx):
    """A femur and a patella in one file, the patella exported inside out: its rays went into the bone and the
    step stopped (normals pointing away); the whole mesh's volume was positive, so only the part can tell."""
    ball, shell = trimesh.creation.icosphere(subdivisions=3, radius=10.0), trimesh.creation.icosphere(
        subdivisions=3, radius=11.5)
    cap = shell.faces[shell.vertices[shell.faces].mean(axis=1)[:, 2] > 4.0]  # the cartilage over each ball's top
    used, index = np.unique(cap, return_inverse=True)
    cap_vertices, cap_faces = shell.vertices[used], index.reshape(-1, 3)
    shift = np.array([40.0, 0.0, 0.0])
    bone = Mesh.from_arrays(np.vstack([ball.vertices, ball.vertices + shift]),
                            np.vstack([ball.faces, ball.faces[:, ::-1] + len(ball.vertices)]), label="bone")
    cartilage = Mesh.from_arrays(np.vstack([cap_vertices, cap_vertices + shift]),
                                 np.vstack([cap_faces, cap_faces + len(cap_vertices)]), label="cartilage")
    _, measured, miss_percent, rays = run(ctx, cartilage, bone)
    assert any("1 of its 2 parts are wound inwards" in w for w in ctx.warnings)
    values = measured.vertex_fields["thickness"]
    second = np.arange(measured.n_vertices) >= len(ball.vertices)
    assert np.isfinite(values[second]).sum() > 0.9 * np.isfinite(values[~second]).sum() > 0
    assert np.nanmedian(np.abs(values - 1.5)) < 0.01
