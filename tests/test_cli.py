"""The CLI as a user runs it: subprocesses, exit codes, JSON on stdout, nothing half-written."""

from __future__ import annotations

import json

import manifold3d
import numpy as np
import pytest
import trimesh

from tests.conftest import REPO, SYNTHETIC, icosphere_mesh

SOLID = REPO / "pipelines" / "solid-volume.yaml"
AREA = REPO / "pipelines" / "area.yaml"


def manifold_volume_area(path):
    tm = trimesh.load(path, process=True)
    solid = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.asarray(tm.vertices, np.float64),
                                                  tri_verts=np.asarray(tm.faces, np.uint64)))
    assert solid.status() == manifold3d.Error.NoError
    return solid.volume(), solid.surface_area()


@pytest.fixture
def closed_stl(tmp_path):
    path = tmp_path / "cartilage_solid.stl"
    sphere = icosphere_mesh(radius=12.5, subdivisions=4)
    trimesh.Trimesh(sphere.vertices, sphere.faces).export(path)
    return path


def check_against_manifold(cli, path):
    document = cli("run", SOLID, path, "--json", check_json=True)
    volume, area = manifold_volume_area(path)
    assert document["results"]["volume"] == {"value": pytest.approx(volume, rel=1e-9), "unit": "mm^3"}
    assert document["results"]["area"] == {"value": pytest.approx(area, rel=1e-9), "unit": "mm^2"}
    return document


def test_solid_volume_matches_manifold3d(cli, closed_stl):
    document = check_against_manifold(cli, closed_stl)
    assert document["pipeline"]["name"] == "solid-volume"
    assert len(document["pipeline"]["sha256"]) == 64
    assert document["inputs"]["cartilage"]["sha256"]
    assert [s["kernel"] for s in document["steps"]] == ["load", "drop_debris", "area", "volume"]
    assert all(s["seconds"] >= 0 and s["peak_memory_mb"] > 0 for s in document["steps"])


def test_solid_volume_on_the_real_hip(cli, real_data):
    check_against_manifold(cli, real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_wo_gap.stl")


def test_area_pipeline_on_the_real_hip(cli, real_data):
    path = real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_wo_gap.stl"
    document = cli("run", AREA, path, "--json", check_json=True)
    assert document["results"]["area"]["value"] == pytest.approx(manifold_volume_area(path)[1], rel=1e-9)


def test_table_output_and_out_folder(cli, closed_stl, tmp_path):
    out = tmp_path / "result"
    completed = cli("run", SOLID, f"cartilage={closed_stl}", "--out", out)
    assert completed.returncode == 0, completed.stderr
    assert "volume" in completed.stdout and "mm^3" in completed.stdout
    document = json.loads((out / "results.json").read_text())
    assert document["results"]["volume"]["unit"] == "mm^3"
    assert "[4/4] volume" in completed.stderr


def test_specimen_folder_binds_by_glob(cli, closed_stl):
    document = cli("run", SOLID, closed_stl.parent, "--json", check_json=True)
    assert document["inputs"]["cartilage"]["path"].endswith("cartilage_solid.stl")


@pytest.mark.parametrize("content, words", [(b"", "file is empty"), (b"solid x\nnot a mesh\n", "not a readable STL"),
                                            (None, "NaN or Inf")])
def test_broken_input_exits_2_with_one_line_and_writes_nothing(cli, tmp_path, content, words):
    path = tmp_path / "cartilage.stl"
    if content is None:
        sphere = icosphere_mesh(subdivisions=1)
        vertices = sphere.vertices.copy()
        vertices[3] = np.nan
        trimesh.Trimesh(vertices, sphere.faces, process=False).export(path)
    else:
        path.write_bytes(content)
    out = tmp_path / "out"
    completed = cli("run", SOLID, path, "--out", out, "--quiet")
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "cartilage.stl" in lines[0]
    assert "Traceback" not in completed.stderr
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")], "staging folder left behind"


def test_kernel_refusal_names_step_and_line(cli, tmp_path):
    open_patch = tmp_path / "cartilage.ply"
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10)
    upper = sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 0
    sphere.submesh([upper], append=True).export(open_patch)
    completed = cli("run", SOLID, open_patch, "--quiet")
    assert completed.returncode == 2
    assert "solid-volume.yaml:" in completed.stderr and "step 4 (volume)" in completed.stderr
    assert "not a closed" in completed.stderr and "boundary edges" in completed.stderr


def test_metres_are_detected_and_scaled(cli, tmp_path):
    path = tmp_path / "cartilage.stl"
    sphere = icosphere_mesh(radius=0.0125, subdivisions=3)
    trimesh.Trimesh(sphere.vertices, sphere.faces).export(path)
    refused = cli("run", SOLID, path, "--quiet")
    assert refused.returncode == 2 and "looks like it is in metres" in refused.stderr and "units" in refused.stderr
    document = cli("run", SOLID, path, "--set", "units=m", "--json", check_json=True)
    volume_m3, _ = manifold_volume_area(path)
    assert document["results"]["volume"]["value"] == pytest.approx(volume_m3 * 1e9, rel=1e-9)
    assert document["params"] == {"units": "m"}


def test_input_binding_errors(cli, closed_stl):
    too_many = cli("run", SOLID, closed_stl, closed_stl)
    assert too_many.returncode == 2 and "takes 1" in too_many.stderr
    missing = cli("run", SOLID)
    assert missing.returncode == 2 and "missing input cartilage" in missing.stderr
    as_param = cli("run", SOLID, "--set", f"cartilage={closed_stl}")
    assert as_param.returncode == 2 and "cartilage is an input, not a param" in as_param.stderr
    assert "cartilage=FILE" in as_param.stderr


def test_validate_and_kernels_commands(cli, tmp_path):
    assert cli("validate", SOLID).returncode == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps:\n  - lod: {path: x.ply}\n  - area: {sclae: 1}\n")
    completed = cli("validate", bad)
    assert completed.returncode == 2
    assert "bad.yaml:2" in completed.stderr and "bad.yaml:3" in completed.stderr
    listing = cli("kernels")
    assert listing.returncode == 0 and "largest_component" in listing.stdout and "( mesh:Mesh -- mesh:Mesh )" in listing.stdout
    one = cli("kernels", "load")
    assert "units (str, default 'mm'" in one.stdout and "one of mm, cm, in, m" in one.stdout
    unknown = cli("kernels", "lod")
    assert unknown.returncode == 2 and "did you mean 'load'" in unknown.stderr


def test_internal_errors_exit_1_without_traceback(cli, tmp_path, closed_stl):
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    (kernels / "broken.py").write_text(
        "from cartpipe import Input, kernel\n"
        "@kernel('explode', pops=[Input('mesh', keep=True)])\n"
        "def explode(ctx, mesh):\n    \"\"\"Always fails.\"\"\"\n    raise ZeroDivisionError('boom')\n")
    pipeline = tmp_path / "p.yaml"
    pipeline.write_text("inputs: {cartilage: x}\nsteps:\n  - load: {path: '${cartilage}'}\n  - explode\n")
    completed = cli("run", pipeline, closed_stl, "--kernels", kernels, "--quiet")
    assert completed.returncode == 1 and "internal error" in completed.stderr and "Traceback" not in completed.stderr
    debug = cli("--debug", "run", pipeline, closed_stl, "--kernels", kernels, "--quiet")
    assert "Traceback" in debug.stderr


def test_peak_memory_is_the_largest_step_peak(cli, closed_stl):
    document = cli("run", SOLID, closed_stl, "--json", check_json=True)
    assert document["peak_memory_mb"] >= max(step["peak_memory_mb"] for step in document["steps"])


MODULE_COMMANDS = ["pipelines", "batch", "synth", "inspect", "precision"]


def test_help_lists_every_command_and_version_prints(cli):
    from cartpipe import __version__

    listing = cli("--help")
    assert listing.returncode == 0
    for command in ["run", "validate", "kernels", *MODULE_COMMANDS]:
        assert f"    {command}" in listing.stdout
    version = cli("--version")
    assert version.returncode == 0 and version.stdout.strip() == f"cartpipe {__version__}"


# An argument each command's own parser has (the placeholder of an unchosen command has none).
OWN_ARGUMENT = {"pipelines": "ACTION", "batch": "--resume", "synth": "--faces", "inspect": "--json",
                "precision": "STUDY"}


@pytest.mark.parametrize("command", MODULE_COMMANDS)
def test_each_command_module_is_configured_when_chosen(cli, command):
    """Only the chosen command's module is imported; its own arguments must still be there."""
    for argv in ([command, "--help"], ["--debug", command, "--help"]):
        completed = cli(*argv)
        assert completed.returncode == 0, completed.stderr
        assert completed.stdout.startswith(f"usage: cartpipe {command} ") and OWN_ARGUMENT[command] in completed.stdout


def test_a_param_set_twice_with_two_values_is_refused(cli):
    # Last-wins was silent: which d0 a result used was only in the order of the command line.
    completed = cli("run", "volume", SYNTHETIC / "layer-scan", "--set", "d0_mm=3", "--set", "d0_mm=2.5")
    assert completed.returncode == 2 and "--set d0_mm is given twice, as 3 and 2.5" in completed.stderr
