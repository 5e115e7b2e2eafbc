import math

import numpy as np
import pytest
import trimesh

from cartpipe.executor import run_pipeline
from cartpipe.pipeline import load_pipeline
from cartpipe.registry import default_registry
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.topology import boundary_vertex_mask as border_vertex_mask
from cartpipe.geometry.vertex_geometry import mean_edge_length
from cartpipe.kernels.denoise import denoise
from cartpipe.geometry.enclosed_volume import enclosed_volume
from tests.conftest import REPO, grid_patch, icosphere_mesh

KERNEL_DEFAULTS = {p.name: p.default for p in denoise.kernel_spec.params}
PAPER_ITERATIONS = 5


def run_kernel(ctx, mesh, **params):
    return denoise(ctx, mesh, **{**KERNEL_DEFAULTS, **params})


def load_mesh(truth, which):
    tm = trimesh.load(truth.path(which), process=False)
    return Mesh.from_arrays(tm.vertices, tm.faces, label=which)


@pytest.fixture(scope="module")
def noisy_shell(tmp_path_factory):
    """Concentric caps with 0.02 mm normal noise at the paper's vertex spacing (~0.18 mm)."""
    params = SpecimenParams.create("sphere-shell", faces=14000, cap_half_angle_deg=20.0, noise_mm=0.02, seed=4)
    return load_truth(generate_specimen(params, tmp_path_factory.mktemp("noisy_shell")))


@pytest.fixture(scope="module")
def noisy_layer(tmp_path_factory):
    """A small `layer` (strongly domed cartilage) with 0.02 mm noise at ~0.18 mm spacing."""
    params = SpecimenParams.create("layer", faces=20000, region_radii=(0.45, 0.35), noise_mm=0.02, seed=11)
    return load_truth(generate_specimen(params, tmp_path_factory.mktemp("noisy_layer")))


def study(truth, **overrides):
    """Results of pipelines/denoise-study.yaml (fill, denoise, stitch, volume) on a specimen."""
    pipeline = load_pipeline(REPO / "pipelines" / "denoise-study.yaml")
    bindings = {"cartilage": truth.path("cartilage"), "bone": truth.path("bone")}
    document = run_pipeline(pipeline, default_registry(), bindings, overrides=overrides, quiet=True)
    return {name: value["value"] for name, value in document["results"].items()}


def test_paper_parameters_remove_noise_without_biasing_area(ctx, noisy_shell):
    mesh = load_mesh(noisy_shell, "cartilage")
    assert mean_edge_length(mesh.vertices, mesh.faces) == pytest.approx(0.18, abs=0.01)
    denoised, area_change, volume_change, swept = run_kernel(ctx, mesh, iterations=PAPER_ITERATIONS)
    before = noisy_shell.distance_to_true_surface(mesh.vertices, "cartilage")
    after = noisy_shell.distance_to_true_surface(denoised.vertices, "cartilage")
    assert np.sqrt(np.mean(after**2)) <= 0.6 * np.sqrt(np.mean(before**2))
    truth_area = noisy_shell["cartilage_area"]
    # Noise of 0.02 mm on 0.18 mm edges inflates the area by ~3 %; denoising removes
    # that (the reported change) and lands on the true area.
    assert triangle_areas(mesh.vertices, mesh.faces).sum() > 1.02 * truth_area
    assert triangle_areas(denoised.vertices, denoised.faces).sum() == pytest.approx(truth_area, rel=0.005)
    assert area_change == pytest.approx(100 * (denoised.to_trimesh().area / mesh.to_trimesh().area - 1), rel=1e-9)
    # The paper's filter shrinks the cap; volume preservation (the default) cancels that
    # to first order (the shift is computed from the vertex areas of each pass).
    _, _, _, paper_swept = run_kernel(ctx, mesh, iterations=PAPER_ITERATIONS, preserve_volume=False)
    assert math.isnan(volume_change) and paper_swept < 0 and abs(swept) < 0.05 * abs(paper_swept)
    assert ctx.report["mean_neighbours"] == pytest.approx(15, abs=3)  # Grabner 5.2: "an average of 15"


def test_closed_volume_changes_by_less_than_a_tenth_of_a_percent(noisy_shell):
    # The shell is 2 mm thick up to its rim: d0 must exceed that, or trimming eats it.
    before = study(noisy_shell, iterations=0, d0_mm=3.0)
    after = study(noisy_shell, iterations=PAPER_ITERATIONS, d0_mm=3.0)
    assert abs(after["volume"] / before["volume"] - 1) < 0.001
    # With fixed borders the swept volumes are exact: the bone's normals point into the solid.
    swept = after["cartilage_swept_volume"] - after["bone_swept_volume"]
    assert after["volume"] - before["volume"] == pytest.approx(swept, rel=1e-6)


def test_volume_preservation_cancels_the_shrinkage_of_a_strongly_curved_layer(noisy_layer):
    before = study(noisy_layer, iterations=0)
    plain = study(noisy_layer, iterations=PAPER_ITERATIONS, preserve_volume=False)
    preserved = study(noisy_layer, iterations=PAPER_ITERATIONS)
    # The plain filter pulls the domed cartilage in by ~0.5 % of this thin layer's volume.
    assert plain["volume"] < 0.997 * before["volume"]
    assert abs(preserved["volume"] / before["volume"] - 1) < 0.001
    assert abs(preserved["cartilage_area"] / noisy_layer["cartilage_area"] - 1) < 0.005


def test_zero_iterations_is_the_identity(ctx):
    sphere = icosphere_mesh(subdivisions=2)
    same, area_change, volume_change, swept = run_kernel(ctx, sphere, iterations=0)
    assert same is sphere and (area_change, volume_change, swept) == (0.0, 0.0, 0.0)
    patch = grid_patch(n=4)
    same, _, volume_change, _ = run_kernel(ctx, patch, iterations=0)
    assert same is patch and math.isnan(volume_change)


def test_border_vertices_stay_fixed_and_the_interior_is_smoothed(ctx):
    patch = grid_patch(n=20, size=4.0)
    rng = np.random.default_rng(6)
    noisy = patch.replace(vertices=patch.vertices + np.outer(rng.normal(0, 0.02, patch.n_vertices),
                                                                         [0, 0, 1]), faces=patch.faces)
    denoised, *_ = run_kernel(ctx, noisy, iterations=3)
    border = border_vertex_mask(patch.faces, patch.n_vertices)
    assert border.sum() == 80 and ctx.report["boundary_vertices_fixed"] == 80
    assert np.array_equal(denoised.vertices[border], noisy.vertices[border])
    assert np.std(denoised.vertices[~border, 2]) < 0.6 * np.std(noisy.vertices[~border, 2])


def test_closed_mesh_reports_its_enclosed_volume_change(ctx):
    sphere = icosphere_mesh(radius=10.0, subdivisions=4)
    rng = np.random.default_rng(7)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    noisy = sphere.replace(vertices=sphere.vertices + radial * rng.normal(0, 0.05, (sphere.n_vertices, 1)), faces=sphere.faces)
    denoised, _, volume_change, swept = run_kernel(ctx, noisy, iterations=2, sigma_s_mm=0.1)
    v0, v1 = (enclosed_volume(m.vertices, m.faces) for m in (noisy, denoised))
    assert volume_change == pytest.approx(100 * (v1 - v0) / v0, rel=1e-9)
    assert swept == pytest.approx(v1 - v0, rel=1e-9) and ctx.report["closed"] is True


def test_volume_pipeline_denoises_by_default_without_moving_the_volume(tmp_path):
    # Grabner 3.3: the scans are denoised before measuring. At 0.02 mm noise on ~0.25 mm
    # edges the noise inflates both areas by ~2 % and so biases 2V / (A1 + A2) by as much;
    # the default passes (after trimming, volume-preserving) land both within 0.5 % of the
    # truth and leave the volume where it was.
    params = SpecimenParams.create("layer", faces=40000, noise_mm=0.02, seed=5)
    truth = load_truth(generate_specimen(params, tmp_path / "noisy"))
    pipeline = load_pipeline(REPO / "pipelines" / "volume.yaml")
    bindings = {"cartilage": truth.path("cartilage"), "bone": truth.path("bone")}

    def run(**overrides):
        document = run_pipeline(pipeline, default_registry(), bindings, overrides=overrides,
                                out_dir=tmp_path / f"out{len(overrides)}", quiet=True)
        return {name: value["value"] for name, value in document["results"].items()}

    default, off = run(), run(denoise_iterations=0)
    assert off["cartilage_area"] > 1.01 * truth["cartilage_area"]
    for name, true_name in (("cartilage_area", "cartilage_area"), ("bone_area", "bone_area"),
                            ("mean_thickness", "mean_thickness_2v")):
        assert default[name] == pytest.approx(truth[true_name], rel=0.005), name
    assert default["volume"] == pytest.approx(off["volume"], rel=2e-4)
    assert default["volume"] == pytest.approx(truth["cartilage_volume"], rel=0.005)


def test_the_denoised_mesh_carries_its_own_face_areas_and_normals(ctx):
    from cartpipe.geometry.areas import triangle_normals

    sphere = icosphere_mesh(radius=10.0, subdivisions=3)
    noisy = sphere.replace(vertices=sphere.vertices * (1 + np.random.default_rng(4).normal(0, 0.003, (sphere.n_vertices, 1))))
    denoised, area_change, *_ = run_kernel(ctx, noisy, iterations=2, sigma_s_mm=0.1)
    assert not np.array_equal(denoised.vertices, noisy.vertices)
    assert np.array_equal(denoised.face_normal_vectors, triangle_normals(denoised.vertices, denoised.faces))
    assert np.array_equal(denoised.face_areas, triangle_areas(denoised.vertices, denoised.faces))
    assert not denoised.face_areas.flags.writeable
    areas = [triangle_areas(m.vertices, m.faces).sum() for m in (noisy, denoised)]
    assert area_change == pytest.approx(100 * (areas[1] / areas[0] - 1), rel=1e-12)
