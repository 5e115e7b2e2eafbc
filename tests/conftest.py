"""Shared fixtures: small analytic meshes, the real-data folder, a CLI runner."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cartpipe.values import Mesh

REPO = Path(__file__).resolve().parents[1]
# A worktree is not next to shared/: CARTPIPE_REAL_DATA names the folder then.
REAL_DATA = Path(os.environ.get("CARTPIPE_REAL_DATA", REPO.parent / "shared" / "real-data"))
SYNTHETIC = REPO / "data" / "synthetic"


@pytest.fixture
def real_data():
    """The public knee and hip meshes; tests using them skip when the folder is absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real-data folder {REAL_DATA} is not present on this machine")
    return REAL_DATA


def icosphere_mesh(radius=10.0, subdivisions=3, label="sphere") -> Mesh:
    tm = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh.from_arrays(tm.vertices, tm.faces, label=label)


def grid_patch(n=10, size=10.0, z=0.0, label="patch") -> Mesh:
    """A flat n x n square patch in the z plane, normals +z."""
    xs = np.linspace(0, size, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Mesh.from_arrays(vertices, faces, label=label)


@pytest.fixture
def sphere():
    return icosphere_mesh()


@pytest.fixture
def patch():
    return grid_patch()


def run_cli(*args, cwd=None, env_extra=None, check_json=False):
    """Run ``python -m cartpipe ARGS`` in a subprocess, as a user would."""
    env = dict(os.environ)
    env.update(env_extra or {})
    completed = subprocess.run([sys.executable, "-m", "cartpipe", *map(str, args)], capture_output=True,
                               text=True, cwd=cwd or REPO, env=env, timeout=600)
    if check_json:
        assert completed.returncode == 0, completed.stderr
        return json.loads(completed.stdout)
    return completed


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def ctx(tmp_path):
    from cartpipe.context import KernelContext

    return KernelContext(step="test", pipeline_dir=tmp_path, quiet=True)


def trimesh_modules_after_run(arguments):
    """(exit code, trimesh modules imported) of ``cartpipe ARGUMENTS`` in a fresh interpreter."""
    code = ("import sys, contextlib, io\nfrom cartpipe.apps.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    code = main({list(map(str, arguments))!r})\n"
            "print(__import__('json').dumps([code, sorted(m for m in sys.modules if m.split('.')[0] == 'trimesh')]))")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300,
                               check=False)
    assert completed.returncode == 0, completed.stderr
    return json.loads(completed.stdout.splitlines()[-1])
