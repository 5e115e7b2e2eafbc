import numpy as np
import pytest
import trimesh

from cartpipe.context import KernelContext
from cartpipe.errors import KernelError, UserError
from cartpipe.kernels.io import load, save
from cartpipe.meshio import write_mesh
from cartpipe.values import Mesh
from tests.conftest import REPO, grid_patch, icosphere_mesh


def sphere_file(tmp_path, radius=10.0, name="bone.stl"):
    path = tmp_path / name
    sphere = icosphere_mesh(radius=radius, subdivisions=2)
    trimesh.Trimesh(sphere.vertices, sphere.faces).export(path)
    return path


def test_load_labels_and_reports(ctx, tmp_path):
    mesh = load(ctx, path=str(sphere_file(tmp_path)), units="mm", label="")
    assert mesh.label == "bone" and mesh.n_faces == 320
    assert ctx.report["units"] == "mm" and ctx.report["faces"] == 320


def test_load_scales_metres_and_refuses_unmarked_metres(ctx, tmp_path):
    path = sphere_file(tmp_path, radius=0.02)
    with pytest.raises(KernelError, match="looks like it is in metres"):
        load(ctx, path=str(path), units="mm", label="")
    mesh = load(ctx, path=str(path), units="m", label="knee")
    assert np.ptp(mesh.vertices, axis=0).max() == pytest.approx(40.0, rel=1e-6)
    with pytest.raises(KernelError, match="probably in mm"):
        load(ctx, path=str(sphere_file(tmp_path, radius=5000, name="big.stl")), units="m", label="")


def test_save_stages_inside_out_and_refuses_escapes(tmp_path):
    staging = tmp_path / "stage"
    staging.mkdir()
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=staging, out_dir=tmp_path / "out", quiet=True)
    sphere = icosphere_mesh(subdivisions=1)
    save(ctx, sphere, path="maps/sphere.ply")
    assert (staging / "maps" / "sphere.ply").is_file()
    for bad in ("/etc/x.ply", "../x.ply", "maps/../../x.ply"):
        with pytest.raises(UserError, match="relative to --out"):
            save(ctx, sphere, path=bad)


def test_save_without_out_is_skipped_and_said(ctx):
    save(ctx, icosphere_mesh(subdivisions=1), path="x.ply")
    assert ctx.report == {"saved": None}


def _layer_file(tmp_path, name, scale, far_piece=None):
    """A 40 mm x 30 mm curved patch written at ``scale`` file units per mm, plus an optional far piece."""
    patch = grid_patch(n=20, size=40.0)
    vertices = patch.vertices * [1.0, 0.75, 1.0]
    vertices[:, 2] = 0.01 * vertices[:, 0] ** 2
    faces = patch.faces
    if far_piece == "vertex":
        vertices = np.vstack([vertices, [1000.0, 0, 0]])
    elif far_piece == "speck":
        faces = np.vstack([faces, len(vertices) + np.array([[0, 1, 2]])])
        vertices = np.vstack([vertices, [[1000.0, 0, 0], [1001, 0, 0], [1000, 1, 0]]])
    path = tmp_path / name
    trimesh.Trimesh(vertices * scale, faces, process=False).export(path)
    return path


@pytest.mark.parametrize("far_piece", ["vertex", "speck"])
def test_units_are_judged_on_the_measured_surface_not_on_a_stray_vertex_or_speck(ctx, tmp_path, far_piece):
    # A metre-scale file with one stray vertex or a speck 1 m away: its full extent (1 unit)
    # looks like mm, the surface itself spans 0.04 units and is in metres.
    path = _layer_file(tmp_path, f"m_{far_piece}.ply", 1e-3, far_piece)
    with pytest.raises(KernelError, match="looks like it is in metres") as refused:
        load(ctx, path=str(path), units="mm", label="")
    assert far_piece == "vertex" or "largest pieces" in str(refused.value)
    mesh = load(ctx, path=str(path), units="m", label="")
    assert ctx.report["extent_mm"] == pytest.approx(40.0, rel=1e-6)
    assert mesh.vertices[:len(mesh.vertices) - (1 if far_piece == "vertex" else 3)].max() <= 40.0 + 1e-9


def test_centimetre_files_are_refused_as_mm_and_scaled_with_units_cm(ctx, tmp_path):
    path = _layer_file(tmp_path, "cm.ply", 0.1)
    with pytest.raises(KernelError, match="centimetres") as refused:
        load(ctx, path=str(path), units="mm", label="")
    assert "units=cm" in str(refused.value) and "min_extent_mm" in str(refused.value)
    mesh = load(ctx, path=str(path), units="cm", label="")
    assert np.ptp(mesh.vertices, axis=0).max() == pytest.approx(40.0, rel=1e-9)
    # A small specimen (4 mm across) is accepted once the user lowers the declared bound.
    small = load(ctx, path=str(path), units="mm", label="", min_extent_mm=1.0)
    assert np.ptp(small.vertices, axis=0).max() == pytest.approx(4.0, rel=1e-9)


def test_a_metre_file_read_as_centimetres_is_told_to_use_metres(ctx, tmp_path):
    # The hint repeated the units the user had just set ("--set units=cm" on a units: cm run).
    path = _layer_file(tmp_path, "m.ply", 0.001)
    with pytest.raises(KernelError, match="metres") as refused:
        load(ctx, path=str(path), units="cm", label="")
    assert "units=m" in str(refused.value) and "units=cm" not in str(refused.value)


def test_a_file_of_degenerate_triangles_is_called_that_not_centimetres(ctx, tmp_path):
    path = tmp_path / "flat.ply"
    line = np.c_[np.arange(6.0), np.zeros(6), np.zeros(6)] * 10.0
    write_mesh(Mesh.from_arrays(line, np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 5]])), path)
    with pytest.raises(KernelError, match="all 4 triangles of the mesh are degenerate"):
        load(ctx, path=str(path), units="mm", label="")


def test_a_cartilage_surface_larger_than_any_joint_is_refused_where_a_bone_would_pass(ctx, tmp_path):
    """A 60 mm hip cartilage read with units: cm (600 mm), or converted from inches to mm twice (1.5 m), gave
    1000 and 16000 times its volume with exit 0: under the 2 m bound for any surface, over a cartilage's 300 mm."""
    path = sphere_file(tmp_path, radius=30.0, name="cartilage.stl")
    assert load(ctx, path=str(path), units="cm", label="").n_faces == 320  # a bone could be 600 mm
    with pytest.raises(KernelError, match=r"would span 600 mm.*max_extent_mm = 300.*probably in mm already") as error:
        load(ctx, path=str(path), units="cm", label="", max_extent_mm=300.0)
    assert "--set units=mm" in error.value.hint
    inches = sphere_file(tmp_path, radius=30.0 * 25.4, name="inches.stl")
    with pytest.raises(KernelError, match="converted from inches twice is 25.4 times too large"):
        load(ctx, path=str(inches), units="mm", label="", max_extent_mm=300.0)
    assert load(ctx, path=str(path), units="mm", label="", max_extent_mm=300.0).n_faces == 320


@pytest.mark.parametrize("pipeline, extra", [("solid-volume.yaml", ()), ("mri-thickness.yaml", ("bone",))])
def test_the_shipped_pipelines_refuse_a_hip_cartilage_read_as_centimetres(real_data, cli, tmp_path, pipeline, extra):
    hip = real_data / "hip-libhip-m3"
    files = [f"cartilage={hip / 'm3_cg_jnt_lhip_fc_wo_gap.stl'}"] + [f"bone={hip / 'm3_lfemur_mm.stl'}" for _ in extra]
    completed = cli("run", REPO / "pipelines" / pipeline, *files, "--set", "units=cm", "--out", tmp_path / "out",
                    "--quiet")
    assert completed.returncode == 2 and "max_extent_mm = 300" in completed.stderr, completed.stderr


def test_an_inch_file_is_read_with_units_in_and_the_hint_names_both_units_that_fit(ctx, tmp_path):
    """A 60 mm cartilage exported in inches is 2.36 units across: the hint said cm only, which gave a
    volume 2.54^3 = 16 times too small with exit 0."""
    path = sphere_file(tmp_path, radius=30.0 / 25.4, name="inches.stl")
    with pytest.raises(KernelError, match="it looks like it is in centimetres or inches") as error:
        load(ctx, path=str(path), units="mm", label="")
    assert "--set units=cm or --set units=in" in error.value.hint and "2.54 times apart" in error.value.hint
    mesh = load(ctx, path=str(path), units="in", label="")
    assert np.ptp(mesh.vertices, axis=0).max() == pytest.approx(60.0, rel=1e-3)
