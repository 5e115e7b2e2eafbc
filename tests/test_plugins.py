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


# A --kernels folder is a package: helper modules (``_*.py``) are imported by its kernels,
# never registered themselves; ``test_*.py`` files are left alone, as in the built-in kernels.
HELPERS = 'FACTOR_OFFSET = 1\n\ndef scaled(count, factor):\n    return count * (factor + FACTOR_OFFSET)\n'
KERNEL_USING_HELPER = textwrap.dedent('''
    from cartpipe import Input, Output, Param, kernel
    {import_line}

    @kernel("{name}", pops=[Input("mesh", keep=True)],
            pushes=[Output("scaled_vertex_count", unit="count")],
            params=[Param("factor", int, 1, description="multiplier", min=1)])
    def counter(ctx, mesh, *, factor):
        """Vertex count times (factor + 1), through the folder's helper module."""
        return scaled(mesh.n_vertices, factor)
''')


def test_kernel_folder_helpers_import_relatively_and_by_package_name(cli, tmp_path, sphere_file):
    folder = tmp_path / "lab-kernels"  # not an identifier: the package is cartpipe_plugins.lab_kernels
    folder.mkdir()
    (folder / "_helpers.py").write_text(HELPERS)
    (folder / "relative.py").write_text(KERNEL_USING_HELPER.format(
        name="relative_count", import_line="from ._helpers import scaled"))
    (folder / "absolute.py").write_text(KERNEL_USING_HELPER.format(
        name="absolute_count", import_line="from cartpipe_plugins.lab_kernels._helpers import scaled"))
    (folder / "test_relative.py").write_text("raise AssertionError('a test file is not kernel code')\n")
    for name in ("relative_count", "absolute_count"):
        document = cli("run", pipeline_using(tmp_path, name), sphere_file, "--kernels", folder, "--json",
                       check_json=True)
        assert document["results"]["scaled_vertex_count"]["value"] == 42 * (3 + 1)
    listing = cli("kernels", "--kernels", folder)
    assert listing.returncode == 0, listing.stderr
    assert kernel_names(listing.stdout) == kernel_names(cli("kernels").stdout) | {"relative_count", "absolute_count"}


def kernel_names(listing) -> set:
    """The kernel names of a ``cartpipe kernels`` listing (each kernel's first line starts with its name)."""
    return {line.split()[0] for line in listing.splitlines() if line and not line[0].isspace()}


def test_same_file_name_in_two_folders_keeps_both_kernels(cli, tmp_path, sphere_file):
    first, second = tmp_path / "lab_a", tmp_path / "lab_b"
    for folder, name in ((first, "count_a"), (second, "count_b")):
        folder.mkdir()
        (folder / "counting.py").write_text(PLUGIN.format(name=name))
    for name in ("count_a", "count_b"):
        document = cli("run", pipeline_using(tmp_path, name), sphere_file, "--kernels", first, "--kernels", second,
                       "--json", check_json=True)
        assert document["results"]["scaled_vertex_count"]["value"] == 126


def test_same_kernel_name_from_two_paths_is_refused_naming_both(cli, tmp_path, sphere_file):
    first, second = tmp_path / "lab_a", tmp_path / "lab_b"
    for folder in (first, second):
        folder.mkdir()
        (folder / "counting.py").write_text(PLUGIN.format(name="folder_count"))
    for command in (["kernels"], ["validate", pipeline_using(tmp_path, "folder_count")],
                    ["run", pipeline_using(tmp_path, "folder_count"), sphere_file]):
        completed = cli(*command, "--kernels", first, "--kernels", second)
        assert completed.returncode == 2, completed.stderr
        message = completed.stderr.strip()
        assert message.count("\n") == 0 and "'folder_count'" in message
        assert str(first / "counting.py") in message and str(second / "counting.py") in message


def test_plugin_kernel_named_like_a_builtin_is_refused(cli, tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "area.py").write_text(PLUGIN.format(name="area"))
    completed = cli("kernels", "--kernels", folder)
    assert completed.returncode == 2
    assert str(folder / "area.py") in completed.stderr and "kernels/area.py" in completed.stderr


def test_two_folders_of_the_same_name_are_refused(cli, tmp_path):
    first, second = tmp_path / "a" / "kernels", tmp_path / "b" / "kernels"
    for folder, name in ((first, "count_a"), (second, "count_b")):
        folder.mkdir(parents=True)
        (folder / "counting.py").write_text(PLUGIN.format(name=name))
    completed = cli("kernels", "--kernels", first, "--kernels", second)
    assert completed.returncode == 2
    assert str(first) in completed.stderr and str(second) in completed.stderr and "rename" in completed.stderr


def test_broken_plugin_file_is_a_user_error_naming_it(cli, tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "_helpers.py").write_text("VALUE = 1\n")
    (folder / "uses_missing.py").write_text("from ._helpers import MISSING\n")
    completed = cli("kernels", "--kernels", folder)
    assert completed.returncode == 2 and "Traceback" not in completed.stderr
    assert str(folder / "uses_missing.py") in completed.stderr and "ImportError" in completed.stderr


def test_builtin_kernels_load_like_a_plugin_folder(cli):
    """The built-in kernels/ folder given as --kernels is the same files: nothing clashes, nothing is added."""
    from tests.conftest import REPO

    builtin = cli("kernels")
    as_plugin = cli("kernels", "--kernels", REPO / "kernels")
    assert builtin.returncode == as_plugin.returncode == 0, as_plugin.stderr
    assert as_plugin.stdout == builtin.stdout
