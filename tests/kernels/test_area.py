"""The area kernel: patches, spheres, and invariance under rigid motion."""

import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.kernels.area import area
from cartpipe.values import Mesh
from tests.conftest import grid_patch, icosphere_mesh


def test_area_of_a_patch_and_a_sphere(ctx):
    assert area(ctx, grid_patch(n=7, size=3.0)) == pytest.approx(9.0, rel=1e-12)
    sphere = icosphere_mesh(radius=5.0, subdivisions=5)
    assert area(ctx, sphere) == pytest.approx(4 * np.pi * 25, rel=2e-3)


def test_area_is_invariant_under_rigid_motion_and_scales_quadratically(ctx):
    sphere = icosphere_mesh(subdivisions=2)
    rotation, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    moved = sphere.replace(vertices=sphere.vertices @ rotation.T * 2.0 + [100, -50, 7], faces=sphere.faces)
    assert area(ctx, moved) == pytest.approx(4 * area(ctx, sphere), rel=1e-12)


def test_duplicated_faces_and_fins_are_refused_not_summed(ctx):
    patch = grid_patch(n=4)
    doubled = Mesh.from_arrays(patch.vertices, np.r_[patch.faces, patch.faces], label="scan")
    with pytest.raises(KernelError, match="shared by more than two faces") as refused:
        area(ctx, doubled)  # twice the area, exit 0, before
    assert "repair" in refused.value.hint
    flat = Mesh.from_arrays(np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)], np.array([[0, 1, 2], [1, 2, 3]]),
                            label="line")
    with pytest.raises(KernelError, match="no area"):
        area(ctx, flat)


def test_faces_naming_a_vertex_twice_are_named_as_such():
    # 50 faces (a, a, b) were blamed on "duplicated faces or fins" only.
    import trimesh

    from cartpipe.context import KernelContext
    from cartpipe.errors import KernelError
    from cartpipe.kernels.area import area
    from cartpipe.values import Mesh

    sphere = trimesh.creation.icosphere(subdivisions=2)
    faces = np.vstack([sphere.faces, sphere.faces[:3, [0, 0, 1]]])
    with pytest.raises(KernelError, match="3 faces name a vertex twice"):
        area(KernelContext(step="t", pipeline_dir=".", quiet=True), Mesh.from_arrays(sphere.vertices, faces, label="m"))


def test_an_area_no_joint_or_bone_has_stops_the_run(cli, real_data):
    # The libhip m3 cartilage (mm) read as cm measured 1,013,998.7 mm^2 with exit 0.
    cartilage = real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_wo_gap.stl"
    wrong = cli("run", "area", cartilage, "--set", "units=cm", "--quiet")
    assert wrong.returncode == 2 and "more than any human joint surface or bone" in wrong.stderr
    assert "--set units=mm" in wrong.stderr
    right = cli("run", "area", cartilage, "--json", "--quiet")
    assert right.returncode == 0
