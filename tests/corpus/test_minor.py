"""Issue 19, item 8: file names starting with '-', non-UTF-8 file names, -0.0, the process's peak memory."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest
import trimesh

from tests.conftest import REPO, run_cli

SOLID = REPO / "pipelines" / "solid-volume.yaml"

SPIKE_KERNEL = '''
import numpy as np
from cartpipe import Input, Output, Param, kernel

@kernel("spike", pops=[Input("mesh", keep=True)], pushes=[Output("negative_zero", unit="1")],
        params=[Param("mb", int, 0, description="MB to allocate and free", unit="MB", min=0, max=4096)])
def spike(ctx, mesh, *, mb):
    """Allocate, touch and free MB megabytes; push -0.0 (test helper)."""
    block = np.ones(mb * 2**20 // 8)
    del block
    return -0.0
'''

SPIKE_PIPELINE = """\
name: spike
inputs:
  cartilage: {glob: "*cart*"}
steps:
  - load: {path: "${cartilage}"}
  - spike: {mb: 200}
  - area
results: [negative_zero, area]
"""


@pytest.fixture
def sphere_file(tmp_path):
    path = tmp_path / "sphere_cart.ply"
    trimesh.creation.icosphere(2, radius=10).export(path)
    return path


def test_a_file_name_starting_with_a_dash_can_be_passed_after_double_dash(tmp_path, sphere_file):
    dashed = tmp_path / "-left_cart.ply"
    dashed.write_bytes(sphere_file.read_bytes())
    for options in ([], ["--quiet"]):
        completed = run_cli("run", SOLID, *options, "--json", "--", "-left_cart.ply", cwd=tmp_path)
        assert completed.returncode == 0, completed.stderr
        assert json.loads(completed.stdout)["inputs"]["cartilage"]["path"] == "-left_cart.ply"


@pytest.mark.skipif(sys.platform in ("win32", "darwin"), reason="file names there are always Unicode")
def test_a_non_utf8_file_name_is_recorded_as_valid_json_text(tmp_path, sphere_file):
    name = b"caf\xe9_cart.ply"
    os.rename(sphere_file, os.path.join(os.fsencode(tmp_path), name))
    out = os.path.join(os.fsencode(tmp_path), b"out\xe9")
    completed = subprocess.run([sys.executable, "-m", "cartpipe", "run", os.fsencode(SOLID), name, b"--json",
                                b"--out", out], cwd=tmp_path, capture_output=True)
    assert completed.returncode == 0, completed.stderr
    for text in (completed.stdout.decode("utf-8"), open(os.path.join(out, b"results.json"), encoding="utf-8").read()):
        assert "\\ud" not in text  # no lone surrogate escapes
        assert json.loads(text)["inputs"]["cartilage"]["path"] == "caf\\xe9_cart.ply"


@pytest.mark.skipif(not hasattr(os, "wait4"), reason="reads the child's own rusage with os.wait4 (POSIX)")
def test_negative_zero_is_reported_as_zero_and_the_process_peak_is_not_reset(tmp_path, sphere_file):
    (tmp_path / "k").mkdir()
    (tmp_path / "k" / "spike.py").write_text(SPIKE_KERNEL)
    pipeline = tmp_path / "spike.yaml"
    pipeline.write_text(SPIKE_PIPELINE)
    process = subprocess.Popen([sys.executable, "-m", "cartpipe", "run", str(pipeline), str(sphere_file), "--json",
                                "--kernels", str(tmp_path / "k")], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
    stdout = process.stdout.read()
    # wait4 gives this child's own rusage: what `time -v` reports, the process's high-water mark
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    assert process.returncode == 0
    document = json.loads(stdout)
    value = document["results"]["negative_zero"]["value"]
    assert value == 0.0 and math.copysign(1.0, value) == 1.0
    spike_step = document["steps"][1]
    assert spike_step["peak_memory_mb"] >= document["steps"][0]["peak_memory_mb"] + 190, spike_step
    assert document["peak_memory_mb"] >= spike_step["peak_memory_mb"]
    assert usage.ru_maxrss / 1024 >= spike_step["peak_memory_mb"] - 1, (usage.ru_maxrss, spike_step)
