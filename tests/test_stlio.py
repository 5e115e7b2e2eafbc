"""The numpy STL reader gives what the trimesh path gave, array for array, and spares its import."""

import json

import numpy as np
import pytest
import trimesh

from cartpipe import meshio
from cartpipe.meshio import MeshFileError, read_mesh
from cartpipe.stlio import FACET, joined_corners, stl_corners
from tests.conftest import icosphere_mesh, trimesh_modules_after_run


def both_readers(data: bytes, path="specimen.stl"):
    """(numpy reader's arrays, trimesh path's arrays) of the same STL bytes."""
    return meshio._read_stl(data, path)[:2], meshio._read_with_trimesh(path, ".stl", data)


def assert_same(ours, theirs):
    (v, f), (tv, tf) = ours, theirs
    assert v.dtype == tv.dtype == np.float64 and f.dtype == tf.dtype == np.int64
    assert np.array_equal(v, tv) and np.array_equal(f, tf)


def test_every_real_stl_file_reads_as_through_trimesh(real_data):
    files = sorted(real_data.rglob("*.stl"))
    assert len(files) >= 20  # the knee and the three hips, binary and ASCII
    for path in files:
        data = path.read_bytes()
        ours = meshio._read_stl(data, path)[:2]
        assert ours[0] is not None, path.name  # none falls back: all are single-solid or binary
        assert_same(ours, meshio._read_with_trimesh(path, ".stl", data))


@pytest.mark.parametrize("file_type", ["stl", "stl_ascii"])
def test_trimesh_exports_read_back_identically(file_type):
    sphere = icosphere_mesh(radius=12.5, subdivisions=3)
    rng = np.random.default_rng(3)
    vertices = sphere.vertices + rng.normal(0.0, 1e-3, sphere.vertices.shape)
    data = trimesh.Trimesh(vertices, sphere.faces, process=False).export(file_type=file_type)
    ours, theirs = both_readers(data.encode() if isinstance(data, str) else data)
    assert_same(ours, theirs)
    assert len(ours[0]) == sphere.n_vertices  # the corners were joined back into the sphere's vertices


def test_a_binary_file_whose_header_says_solid_is_read_as_binary():
    facets = np.zeros(2, FACET)
    facets["corners"] = [[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]]]
    data = b"solid exported by a scanner".ljust(80) + (2).to_bytes(4, "little") + facets.tobytes()
    ours, theirs = both_readers(data)
    assert_same(ours, theirs)
    assert ours[1].tolist() == [[0, 1, 2], [1, 3, 2]]


def test_joining_rounds_at_1e8_and_keeps_first_occurrences():
    """Corners 1e-10 apart are one vertex, 1e-6 apart two; -0.0 and 0.0 are one; degenerate facets stay."""
    corners = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0],
                        [1 + 1e-10, 0, 0], [1, 1, 0], [0, 1 + 1e-6, 0],
                        [-0.0, 0, 0], [0, 0, 0], [1, 1, 0]])
    vertices, faces = joined_corners(corners)
    assert faces.tolist() == [[0, 1, 2], [1, 3, 4], [0, 0, 3]]
    assert vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 1 + 1e-6, 0]]
    text = "solid t\n" + "".join("facet normal 0 0 1\nouter loop\n" + "".join(
        f"vertex {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in corners[i:i + 3]) + "endloop\nendfacet\n"
        for i in range(0, 9, 3)) + "endsolid t\n"
    assert_same(*both_readers(text.encode()))


def test_files_this_reader_does_not_take_go_to_trimesh(tmp_path):
    """Two solids, a corner count that is not three per facet, an empty binary file: None, not a guess."""
    solid = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).export(file_type="stl_ascii").encode()
    assert stl_corners(solid + b"\n" + solid) is None
    assert stl_corners(b"solid t\nvertex 0 0 0\nvertex 1 0 0\nendsolid t\n") is None
    assert stl_corners(bytes(80) + (0).to_bytes(4, "little")) is None
    assert stl_corners(b"solid t\nvertex 0 0 zero\nendsolid t\n") is None
    path = tmp_path / "two.stl"
    path.write_bytes(solid + b"\n" + solid)
    _, faces = read_mesh(path)  # trimesh's scene of two solids, concatenated
    assert len(faces) == 2


def test_bad_coordinates_are_refused_before_joining(tmp_path):
    facets = np.zeros(1, FACET)
    facets["corners"] = [[[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]]
    path = tmp_path / "nan.stl"
    path.write_bytes(bytes(80) + (1).to_bytes(4, "little") + facets.tobytes())
    with pytest.raises(MeshFileError, match="NaN or Inf"):
        read_mesh(path)


def test_a_run_on_stl_files_never_imports_trimesh(tmp_path):
    """The hips' and knee's files are STL: reading them no longer costs trimesh's import."""
    sphere = icosphere_mesh(radius=10.0, subdivisions=3)
    path = tmp_path / "solid.stl"
    path.write_bytes(trimesh.Trimesh(sphere.vertices, sphere.faces, process=False).export(file_type="stl"))
    code, imported = trimesh_modules_after_run(["run", "area", f"surface={path}", "--out", str(tmp_path / "out"), "--json"])
    assert code == 0 and imported == []
    stored = sphere.vertices.astype(np.float32).astype(np.float64)  # binary STL holds float32 corners
    assert json.loads((tmp_path / "out" / "results.json").read_text())["results"]["area"]["value"] == \
        pytest.approx(trimesh.Trimesh(stored, sphere.faces).area, rel=1e-12)
