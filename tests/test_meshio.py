"""Mesh reading and writing: every format, the .iv reader, and clear errors for broken files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cartpipe.errors import MeshFileError
from cartpipe.meshio import read_inventor, read_mesh, write_mesh
from cartpipe.values import Mesh
from tests.conftest import icosphere_mesh

IV_TWO_GROUPS = """#Inventor V2.1 ascii
# exported by a scanner
Separator {
  Coordinate3 { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0 ] }
  IndexedFaceSet { coordIndex [ 0, 1, 2, 3, -1 ] }
}
Separator {
  Coordinate3 { point [ 5 0 0, 6 0 0, 5 1 0 ] }
  IndexedFaceSet { coordIndex [ 0, 1, 2, -1 ] }
}
"""


def test_inventor_reader_fans_polygons_and_offsets_groups(tmp_path):
    path = tmp_path / "scan.iv"
    path.write_text(IV_TWO_GROUPS)
    vertices, faces = read_inventor(path)
    assert vertices.shape == (7, 3)
    assert faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6]]


def test_inventor_reader_matches_trimesh_on_a_sphere(tmp_path):
    sphere = icosphere_mesh(subdivisions=2)
    points = ",\n".join(" ".join(f"{c:.17g}" for c in v) for v in sphere.vertices)
    indices = ",\n".join(f"{a}, {b}, {c}, -1" for a, b, c in sphere.faces)
    path = tmp_path / "sphere.iv"
    path.write_text(f"#Inventor V2.0 ascii\nSeparator {{ Coordinate3 {{ point [ {points} ] }}\n"
                    f"IndexedFaceSet {{ coordIndex [ {indices} ] }} }}\n")
    vertices, faces = read_mesh(path)
    np.testing.assert_array_equal(faces, sphere.faces)
    np.testing.assert_allclose(vertices, sphere.vertices, rtol=0, atol=1e-12)


@pytest.mark.parametrize("suffix, kwargs", [(".ply", {"encoding": "ascii"}), (".ply", {"encoding": "binary"}),
                                            (".stl", {"file_type": "stl_ascii"}), (".stl", {}), (".obj", {}),
                                            (".off", {})])
def test_formats_round_trip(tmp_path, suffix, kwargs):
    sphere = icosphere_mesh(subdivisions=2)
    path = tmp_path / f"s{suffix}"
    tm = trimesh.Trimesh(sphere.vertices, sphere.faces, process=False)
    data = tm.export(file_type=kwargs.pop("file_type", suffix[1:]), **kwargs)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    vertices, faces = read_mesh(path)
    assert len(faces) == sphere.n_faces
    # STL stores no shared vertices: they must be joined again, or every triangle is its own component.
    assert len(vertices) == sphere.n_vertices
    assert abs(trimesh.Trimesh(vertices, faces).area - tm.area) < 1e-3


@pytest.mark.parametrize("name, content, words", [
    ("empty.ply", b"", "file is empty"),
    ("text.ply", b"this is not a mesh\n", "not a readable PLY"),
    ("text.stl", b"hello", "not a readable STL mesh"),
    ("points.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   b"end_header\n0 0 0\n1 0 0\n0 1 0\n", "but no faces"),
    ("nan.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n",
     "NaN or Inf"),
    ("range.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "range"),
    ("bad.iv", b"not inventor", "not an OpenInventor"),
    ("scan.xyz", b"0 0 0", "unsupported mesh format"),
])
def test_broken_files_name_the_file(tmp_path, name, content, words):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshFileError) as info:
        read_mesh(path)
    assert words in str(info.value)
    assert name in str(info.value)


def test_write_ply_keeps_vertex_fields(tmp_path):
    sphere = icosphere_mesh(subdivisions=1)
    thickness = np.linspace(0, 3, sphere.n_vertices)
    closest = np.arange(sphere.n_vertices * 3, dtype=float).reshape(-1, 3)
    mesh = sphere.with_fields(vertex={"thickness": thickness, "closest_point": closest})
    path = tmp_path / "out.ply"
    write_mesh(mesh, path)
    stored = trimesh.load(path, process=False).metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_allclose(stored["thickness"], thickness, rtol=1e-12)
    np.testing.assert_allclose(stored["closest_point_2"], closest[:, 2], rtol=1e-12)
    assert not list(tmp_path.glob(".*part")), "temporary file left behind"


def test_mesh_fields_must_match_sizes():
    with pytest.raises(ValueError, match="thickness"):
        Mesh.from_arrays(np.zeros((3, 3)), [[0, 1, 2]], vertex_fields={"thickness": np.zeros(2)})


def test_color_field_becomes_vertex_colours(tmp_path):
    sphere = icosphere_mesh(subdivisions=1)
    colors = np.zeros((sphere.n_vertices, 4), dtype=np.uint8)
    colors[:, 0], colors[:, 3] = np.arange(sphere.n_vertices), 255
    path = tmp_path / "map.ply"
    write_mesh(sphere.with_fields(vertex={"color": colors}), path)
    loaded = trimesh.load(path, process=False)
    np.testing.assert_array_equal(loaded.visual.vertex_colors, colors)
    assert "color_0" not in loaded.metadata["_ply_raw"]["vertex"]["data"].dtype.names
