"""Issue 19: hostile input is an exit-2 message (pipeline file and line, input file, step, fix), never exit 1.

Each case runs ``cartpipe`` in-process on a small file; none computes more than a load.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
import sys

import numpy as np
import pytest
import trimesh

from cartpipe.apps.cli import main
from tests.conftest import REPO, SYNTHETIC
from tests.corpus.build import _ascii_ply

VOLUME = REPO / "pipelines" / "volume.yaml"
CONTACT = REPO / "pipelines" / "contact.yaml"
SOLID = REPO / "pipelines" / "solid-volume.yaml"
# Where the load step of solid-volume.yaml is written.
_LOAD_LINE = next(n for n, line in enumerate(SOLID.read_text().splitlines(), 1) if line.startswith("  - load:"))
_INPUT_LINE = next(n for n, line in enumerate(SOLID.read_text().splitlines(), 1) if line.startswith("  cartilage:"))
SOLID_LOAD = f"{SOLID}:{_LOAD_LINE}: step 1 (load): "


def cli(*args):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    assert "Traceback" not in stderr.getvalue() and "internal error" not in stderr.getvalue(), stderr.getvalue()
    return rc, stdout.getvalue(), stderr.getvalue()


def refused(*args):
    """The one error line of a run that must exit 2 before publishing anything."""
    rc, stdout, stderr = cli(*args)
    assert rc == 2, stderr
    assert stdout == ""
    lines = [line for line in stderr.splitlines() if line.startswith("cartpipe: error: ")]
    assert lines, stderr
    return lines[0][len("cartpipe: error: "):]


@pytest.fixture
def sphere(tmp_path):
    tm = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    return tm


def write(tm, path):
    tm.export(path)
    return path


# ---------------------------------------------------------------- pipeline files


@pytest.mark.parametrize("levels", [1000, 100_000])
def test_deep_yaml_is_refused_before_composing(tmp_path, levels):
    pipeline = tmp_path / "deep.yaml"
    pipeline.write_text("steps: " + "[" * levels + "]" * levels + "\n")
    message = refused("validate", pipeline)
    assert message.startswith(f"{pipeline}:1: pipeline is nested more than 50 levels deep")


def test_absolute_and_parent_input_globs_are_refused(tmp_path):
    for glob in ("/etc/*", "../*cart*", "~/scans/*"):
        pipeline = tmp_path / "glob.yaml"
        pipeline.write_text(f'inputs:\n  cartilage: {{glob: "{glob}"}}\nsteps:\n  - load: {{path: "${{cartilage}}"}}\n')
        message = refused("validate", pipeline)
        assert message.startswith(f"{pipeline}:2: input 'cartilage': glob {glob!r} must be relative"), message


def test_a_yaml_date_param_is_refused_by_validate_and_text_from_set_is_kept(tmp_path):
    pipeline = tmp_path / "dated.yaml"
    body = SOLID.read_text().replace("params:\n", "params:\n  scan_date: 2024-05-01\n")
    pipeline.write_text(body)
    message = refused("validate", pipeline)
    line = body.splitlines().index("  scan_date: 2024-05-01") + 1
    assert message.startswith(f"{pipeline}:{line}: param scan_date: datetime.date(2024, 5, 1) is a YAML date"), message
    assert 'quote it to make it text: scan_date: "2024-05-01"' in message
    pipeline.write_text(body.replace("2024-05-01", '"2024-05-01"'))
    rc, stdout, stderr = cli("run", pipeline, SYNTHETIC / "layer-clean" / "cartilage.ply", "--json", "--set",
                             "scan_date=2024-06-02", "--set", "units=mm")
    # the open cartilage surface is refused by `volume`, after the params were accepted
    assert rc == 2 and "step 4 (volume)" in stderr, stderr


def test_param_defaults_referring_to_params_are_resolved_or_refused(tmp_path):
    pipeline = tmp_path / "refs.yaml"
    text = SOLID.read_text().replace("params:\n", 'params:\n  base: "${unit_name}"\n  unit_name: mm\n')
    pipeline.write_text(text.replace('units: "${units}"', 'units: "${base}"'))
    assert cli("validate", pipeline)[0] == 0
    pipeline.write_text(text.replace('"${unit_name}"', '"${base}"'))
    assert "param base: its default refers to itself" in refused("validate", pipeline)
    pipeline.write_text(text.replace('"${unit_name}"', '"${nothing}"'))
    assert "param base: ${nothing} is not a pipeline param" in refused("validate", pipeline)


# ---------------------------------------------------------------- parameters


@pytest.mark.parametrize("value", [".nan", "nan", ".inf", "-.inf"])
@pytest.mark.parametrize("param", ["eps1_mm", "eps2_mm"])
def test_nan_and_inf_contact_epsilons_are_refused(param, value):
    message = refused("run", CONTACT, SYNTHETIC / "contact", "--set", f"{param}={value}")
    assert message.startswith(f"{CONTACT}: --set {param}: ") and "NaN or Inf" in message, message


def test_a_nan_kernel_parameter_written_in_the_pipeline_is_refused(tmp_path):
    pipeline = tmp_path / "nan.yaml"
    pipeline.write_text(VOLUME.read_text().replace('d0_mm: "${d0_mm}"', "d0_mm: .nan"))
    assert "d0_mm: .nan" in pipeline.read_text()
    message = refused("validate", pipeline)
    assert "parameter d0_mm (float) must be a finite number, got nan" in message, message


@pytest.mark.parametrize("value", ["1e9", "1000000000", "101"])
def test_counts_have_a_maximum(value):
    message = refused("run", CONTACT, SYNTHETIC / "contact", "--set", f"denoise_iterations={value}")
    assert "step 3 (denoise): parameter iterations (int) must be <= 100 count" in message, message


def test_a_count_without_a_declared_maximum_is_bounded(tmp_path):
    pipeline = tmp_path / "holes.yaml"
    pipeline.write_text(SOLID.read_text().replace("  - drop_debris\n",
                                                  "  - drop_debris\n  - fill_holes: {max_edges: 10000000}\n"))
    assert "parameter max_edges (int) must be at most 1e+06" in refused("validate", pipeline)


# ---------------------------------------------------------------- input files


def test_mesh_file_errors_name_pipeline_line_step_file_and_fix(tmp_path):
    empty = tmp_path / "cartilage.ply"
    empty.write_bytes(b"")
    message = refused("run", SOLID, empty)
    assert message == (f"{SOLID_LOAD}{empty}: file is empty (re-export the scan as a triangulated PLY or STL, "
                       "and check the copy is complete (file size))"), message
    assert f"{empty}:" + "1" not in message  # no pipeline line number attached to the mesh file


def test_trimesh_texts_do_not_leak(tmp_path, sphere):
    good = write(sphere, tmp_path / "good.ply").read_bytes()
    cases = {"truncated.ply": good[: len(good) // 2], "tail.ply": good + b"\x00" * 7,
             "header_only.ply": good[: good.index(b"end_header")], "garbage.stl": b"solid x\nfacet 1 2\n",
             "bad.off": b"OFF\n3 1\n0 0\n", "bad.obj": b"v 0 0 x\nf 1 2 9\n"}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        message = refused("run", SOLID, path)
        assert message.startswith(f"{SOLID_LOAD}{path}: ") and "(re-export" in message, message
        for leak in ("unexpected length", "list index", "Error:", "Traceback", "could not convert"):
            assert leak not in message, message


def test_a_folder_a_symlink_loop_and_a_fifo_are_not_reported_missing(tmp_path):
    folder = tmp_path / "scan_cart.ply"
    folder.mkdir()
    assert refused("run", SOLID, f"cartilage={folder}").endswith(
        f"{SOLID}:{_INPUT_LINE}: input cartilage: {folder}: is a folder, not a mesh file "
        "(name a mesh file, or pass a specimen folder as the only input)")
    loop = tmp_path / "loop_cart.ply"
    os.symlink(tmp_path / "loop2.ply", loop)
    os.symlink(loop, tmp_path / "loop2.ply")
    assert "input cartilage: " + f"{loop}: is a symlink loop" in refused("run", SOLID, loop)
    assert "file not found (check the path" in refused("run", SOLID, tmp_path / "missing.ply")
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "fifo.ply"
        os.mkfifo(fifo)
        assert "is not a regular file (a pipe or a device?)" in refused("run", SOLID, fifo)


@pytest.mark.parametrize("scale", [1e30, 1e300])
def test_absurd_coordinates_are_refused_at_load(tmp_path, sphere, scale):
    huge = sphere.copy()
    huge.vertices = huge.vertices * scale
    ascii_ply = tmp_path / "huge.ply"
    ascii_ply.write_text(_ascii_ply(huge.vertices, huge.faces).replace("property float", "property double"))
    stl = tmp_path / "huge.stl"
    stl.write_bytes(_ascii_stl(huge, b"huge"))
    for path in (ascii_ply, stl):
        message = refused("run", SOLID, path)
        assert message.startswith(f"{SOLID_LOAD}{path}: coordinates reach ") and "re-export in mm" in message


def test_a_mesh_collapsed_to_a_point_is_not_called_metres(tmp_path, sphere):
    point = sphere.copy()
    point.vertices = np.zeros_like(point.vertices) + 3.0
    path = write(point, tmp_path / "point.ply")
    message = refused("run", SOLID, path)
    assert "are at one point; the surface has no extent" in message and "metres" not in message


def _ascii_stl(tm, name: bytes) -> bytes:
    lines = [b"solid " + name]
    for face in tm.faces:
        lines += [b"facet normal 0 0 0", b"outer loop"]
        lines += [("vertex %r %r %r" % tuple(map(float, tm.vertices[i]))).encode() for i in face]
        lines += [b"endloop", b"endfacet"]
    return b"\n".join(lines + [b"endsolid " + name]) + b"\n"


def test_latin1_names_and_comments_load_without_optional_modules(tmp_path, sphere, monkeypatch):
    for optional in ("charset_normalizer", "chardet"):  # trimesh's fallbacks for non-UTF-8 text
        monkeypatch.setitem(sys.modules, optional, None)  # importing it now raises ImportError
    expected = trimesh.Trimesh(sphere.vertices, sphere.faces).volume
    binary = bytearray(sphere.export(file_type="stl"))
    binary[:12] = "Knie rechts ".encode("latin-1").replace(b" ", "\xe9".encode("latin-1"))
    ply = sphere.export(file_type="ply", encoding="ascii")
    files = {
        "ascii.stl": _ascii_stl(sphere, "caf\xe9 genou".encode("latin-1")),
        "binary.stl": bytes(binary),
        "comment.ply": ply.replace(b"end_header", "comment Gel\xe4nk\nend_header".encode("latin-1")),
        "comment.obj": "# Gel\xe4nk\n".encode("latin-1") + sphere.export(file_type="obj").encode(),
        "comment.off": sphere.export(file_type="off").encode().replace(b"OFF\n", "OFF\n# Gel\xe4nk\n".encode("latin-1"), 1),
    }
    assert struct.unpack("<I", files["binary.stl"][80:84])[0] == len(sphere.faces)
    for name, data in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        rc, stdout, stderr = cli("run", SOLID, path, "--json")
        assert rc == 0, (name, stderr)
        assert math.isclose(json.loads(stdout)["results"]["volume"]["value"], expected, rel_tol=1e-6), name


def test_inspect_flags_what_load_refuses(tmp_path, sphere):
    triangle = tmp_path / "triangle.ply"
    triangle.write_text(_ascii_ply(np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]), [[0, 1, 2]]))
    rc, stdout, stderr = cli("inspect", triangle)
    assert rc == 0 and "problem: only 1 triangle(s): `load` refuses fewer than 4" in stdout, stdout
    huge = tmp_path / "huge.ply"
    huge.write_text(_ascii_ply(sphere.vertices * 1e30, sphere.faces).replace("property float", "property double"))
    assert refused("inspect", huge).startswith(f"{huge}: coordinates reach ")
