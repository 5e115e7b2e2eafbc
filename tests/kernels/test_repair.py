"""The repair kernel: a dirty scan comes back closed and clean, with its counts; refusals."""

import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.values import Mesh
from cartpipe.geometry.diagnose import diagnose
from cartpipe.kernels.repair import repair
from cartpipe.geometry.enclosed_volume import enclosed_volume
from tests.conftest import icosphere_mesh
from tests.geometry.test_diagnose import dirty_sphere


def test_repair_restores_the_closed_sphere(ctx):
    sphere, vertices, faces = dirty_sphere()
    repaired = repair(ctx, Mesh.from_arrays(vertices, faces, label="scan"), merge_tolerance_mm=1e-6)
    report = diagnose(repaired.vertices, repaired.faces)
    assert report["closed"] and report["faces"] == sphere.n_faces and report["vertices"] == sphere.n_vertices
    assert enclosed_volume(repaired.vertices, repaired.faces) == pytest.approx(
        enclosed_volume(sphere.vertices, sphere.faces), rel=1e-12)
    assert ctx.report["before"]["duplicate_faces"] == 3 and ctx.report["after"]["duplicate_faces"] == 0
    assert repaired.label == "scan"


def test_repair_of_only_degenerate_faces_is_refused(ctx):
    with pytest.raises(KernelError, match="no faces left"):
        repair(ctx, Mesh.from_arrays(np.array([[0., 0, 0], [1, 0, 0], [2, 0, 0]]), [[0, 1, 2]]), merge_tolerance_mm=1e-6)


def test_without_pymeshlab_the_error_says_how_to_install_it(ctx, monkeypatch, cli):
    import sys

    monkeypatch.setitem(sys.modules, "pymeshlab", None)  # `import pymeshlab` now raises ImportError
    with pytest.raises(KernelError, match=r"needs pymeshlab, which is not installed.*pip install 'cartpipe\[repair\]'"):
        repair.kernel_spec.func(ctx, icosphere_mesh(), merge_tolerance_mm=1e-6)
    documented = cli("kernels", "repair")
    assert documented.returncode == 0 and "pip install 'cartpipe[repair]'" in documented.stdout


def test_a_soup_rounded_in_float32_far_from_the_origin_is_named_with_the_tolerance_that_merges_it(ctx):
    # A CT hip's soup written in float32 at 824 mm: its copies of a vertex differ by the rounding
    # (6e-5 mm), over the default tolerance; it stayed a soup and the next step stopped on its
    # boundary edges, with a hint to repair it.
    sphere = icosphere_mesh(subdivisions=2, radius=10.0)
    corners = sphere.vertices[sphere.faces].reshape(-1, 3) + [824.0, -300.0, 100.0]
    rng = np.random.default_rng(0)
    soup = Mesh.from_arrays(corners + rng.uniform(-3e-5, 3e-5, corners.shape), np.arange(len(corners)).reshape(-1, 3))
    ctx.warnings.clear()
    still = repair(ctx, soup, merge_tolerance_mm=1e-6)
    assert diagnose(still.vertices, still.faces)["boundary_edges"] > 0
    assert len(ctx.warnings) == 1 and "set merge_tolerance_mm to" in ctx.warnings[0]
    suggested = float(ctx.warnings[0].rsplit("set merge_tolerance_mm to ", 1)[1].split()[0])
    ctx.warnings.clear()
    merged = repair(ctx, soup, merge_tolerance_mm=suggested)
    assert diagnose(merged.vertices, merged.faces)["boundary_edges"] == 0 and not ctx.warnings
