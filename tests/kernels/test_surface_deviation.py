"""The surface_deviation kernel: the deviation map of one pair of scans, alone and in a pipeline."""

import json

import numpy as np
import pytest
import trimesh

from cartpipe.errors import KernelError
from cartpipe.kernels.surface_deviation import surface_deviation_kernel
from tests.conftest import grid_patch


def test_surface_deviation_kernel_maps_one_pair(ctx):
    scan = grid_patch(n=20, size=10.0, label="scan")
    reference = scan.replace(vertices=scan.vertices + [0.013, 0.029, 0.05], faces=scan.faces,
                             label="reference")
    measured, kept, mean, sd, overlap = surface_deviation_kernel(ctx, scan, reference, method="ray", max_mm=1.0)
    assert kept is reference and measured.label == "scan"
    deviation = measured.vertex_fields["deviation"]
    assert np.allclose(deviation[np.isfinite(deviation)], 0.05) and mean == pytest.approx(0.05) and sd < 1e-9
    assert overlap == pytest.approx(100.0 * np.isfinite(deviation).sum() / scan.n_vertices) and 80 < overlap < 100
    with pytest.raises(KernelError, match="overlap"):
        surface_deviation_kernel(ctx, scan, reference, method="closest", max_mm=0.01)


def test_surface_deviation_kernel_in_a_pipeline(tmp_path, capsys):
    from cartpipe.apps.cli import main

    scan = grid_patch(n=20, size=10.0)
    scan.to_trimesh().export(tmp_path / "scan.ply")
    trimesh.Trimesh(scan.vertices + [0.013, 0.029, -0.02], scan.faces).export(tmp_path / "reference.ply")
    (tmp_path / "deviation.yaml").write_text(
        "name: deviation\ninputs:\n  scan: {}\n  reference: {}\nsteps:\n"
        "  - load: {path: '${scan}'}\n  - load: {path: '${reference}'}\n"
        "  - surface_deviation: {method: closest}\n  - drop\n  - save: {path: deviation.ply}\n"
        "results: [deviation_mean, deviation_sd, deviation_overlap]\n")
    assert main(["run", str(tmp_path / "deviation.yaml"), str(tmp_path / "scan.ply"), str(tmp_path / "reference.ply"),
                 "--out", str(tmp_path / "out"), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    assert results["deviation_mean"] == {"value": pytest.approx(-0.02), "unit": "mm"}
    assert (tmp_path / "out" / "deviation.ply").is_file()
