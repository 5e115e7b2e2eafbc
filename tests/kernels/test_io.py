import numpy as np
import pytest
import trimesh

from cartpipe.context import KernelContext
from cartpipe.errors import KernelError, UserError
from cartpipe.kernels.io import load, save
from tests.conftest import icosphere_mesh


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
