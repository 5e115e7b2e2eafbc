"""Third-party kernels: a ``--kernels`` folder and an installed ``cartpipe.kernels`` entry point."""

from __future__ import annotations

import textwrap

import pytest
import trimesh

from tests.conftest import icosphere_mesh

PLUGIN = textwrap.dedent('''
    from cartpipe import Input, Output, Param, kernel

    @kernel("{name}", pops=[Input("mesh", keep=True)],
            pushes=[Output("scaled_vertex_count", unit="count")],
            params=[Param("factor", int, 1, description="multiplier", min=1)])
    def counter(ctx, mesh, *, factor):
        """Vertex count times a factor (a test plugin)."""
        return mesh.n_vertices * factor
''')


@pytest.fixture
def sphere_file(tmp_path):
    path = tmp_path / "surface.ply"
    sphere = icosphere_mesh(subdivisions=1)
    trimesh.Trimesh(sphere.vertices, sphere.faces).export(path)
    return path


def pipeline_using(tmp_path, name):
    path = tmp_path / f"{name}.yaml"
    path.write_text(f"inputs: {{surface: a mesh}}\nsteps:\n  - load: {{path: '${{surface}}'}}\n"
                    f"  - {name}: {{factor: 3}}\nresults: [scaled_vertex_count]\n")
    return path


def test_kernel_folder(cli, tmp_path, sphere_file):
    folder = tmp_path / "my_kernels"
    folder.mkdir()
    (folder / "counting.py").write_text(PLUGIN.format(name="folder_count"))
    document = cli("run", pipeline_using(tmp_path, "folder_count"), sphere_file, "--kernels", folder, "--json",
                   check_json=True)
    assert document["results"]["scaled_vertex_count"] == {"value": 42 * 3, "unit": "count"}
    assert cli("validate", pipeline_using(tmp_path, "folder_count")).returncode == 2  # unknown without --kernels


def test_entry_point_plugin(cli, tmp_path, sphere_file):
    # A minimal installed distribution: a module plus dist-info metadata declaring the entry point.
    site = tmp_path / "site"
    site.mkdir()
    (site / "cartpipe_demo_plugin.py").write_text(PLUGIN.format(name="plugin_count"))
    info = site / "cartpipe_demo_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: cartpipe-demo-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[cartpipe.kernels]\ndemo = cartpipe_demo_plugin\n")
    document = cli("run", pipeline_using(tmp_path, "plugin_count"), sphere_file, "--json",
                   env_extra={"PYTHONPATH": str(site)}, check_json=True)
    assert document["results"]["scaled_vertex_count"]["value"] == 126
    listing = cli("kernels", "plugin_count", env_extra={"PYTHONPATH": str(site)})
    assert "cartpipe_demo_plugin" in listing.stdout and "factor (int, default 1" in listing.stdout
