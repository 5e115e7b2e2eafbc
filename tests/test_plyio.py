"""The numpy PLY reader and writer: round trips, every encoding and type, identity with trimesh, broken files.

The reference for "what cartpipe read before" is trimesh, called here directly; the
reference for "what other programs read from cartpipe's files" is plyfile and VTK.
"""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import plyfile
import pytest
import trimesh

from cartpipe.errors import MeshFileError
from cartpipe.meshio import _read_ply, _read_with_trimesh, mesh_to_trimesh, ply_file_bytes, read_mesh, write_mesh
from cartpipe.plyio import UnusualPly, parse_ply, ply_bytes
from tests.conftest import REPO, SYNTHETIC, icosphere_mesh, trimesh_modules_after_run
from tests.test_meshio import fielded_sphere

ENCODINGS = ("binary_little_endian", "binary_big_endian", "ascii")


def trimesh_arrays(data: bytes):
    """What trimesh reads from a PLY file, the way cartpipe read every PLY file before."""
    loaded = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
    return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces, dtype=np.int64)


def assert_read_as_trimesh_reads(data: bytes):
    """The numpy reader takes the file and returns exactly trimesh's vertices and faces."""
    vertices, faces, _, _ = _read_ply(data)
    assert vertices is not None, "the numpy reader did not take this file"
    expected_vertices, expected_faces = trimesh_arrays(data)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    np.testing.assert_array_equal(vertices, expected_vertices)
    np.testing.assert_array_equal(faces, expected_faces)


def plyfile_bytes(vertex_columns, faces, *, text=False, byte_order="<", count_type="u1", index_type="i4",
                  index_name="vertex_indices", face_columns=(), comments=()):
    """A PLY file written by plyfile (an independent writer) with the given property types."""
    vertex = np.empty(len(vertex_columns[0][1]), dtype=[(name, values.dtype) for name, values in vertex_columns])
    for name, values in vertex_columns:
        vertex[name] = values
    face = np.empty(len(faces), dtype=[(index_name, "O")] + [(name, values.dtype) for name, values in face_columns])
    face[index_name] = list(np.asarray(faces).astype(index_type))
    for name, values in face_columns:
        face[name] = values
    elements = [plyfile.PlyElement.describe(vertex, "vertex"),
                plyfile.PlyElement.describe(face, "face", len_types={index_name: count_type},
                                            val_types={index_name: index_type})]
    stream = io.BytesIO()
    plyfile.PlyData(elements, text=text, byte_order=byte_order, comments=list(comments)).write(stream)
    return stream.getvalue()


def sphere_columns(dtype="f4"):
    sphere = icosphere_mesh(subdivisions=2)
    return sphere, [(axis, sphere.vertices[:, k].astype(dtype)) for k, axis in enumerate("xyz")]


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_a_written_file_reads_back_with_its_fields(encoding):
    mesh = fielded_sphere()
    colors = mesh.vertex_fields["color"]
    vertex = [("thickness", mesh.vertex_fields["thickness"]),
              ("closest_face", mesh.vertex_fields["closest_face"].astype(np.int32)),
              ("closest_on_boundary", mesh.vertex_fields["closest_on_boundary"].astype(np.uint8))]
    face = [("region", mesh.face_fields["region"].astype(np.int32)), ("face_area", mesh.face_fields["face_area"])]
    ply = parse_ply(ply_bytes(mesh.vertices, mesh.faces, vertex, face, colors, encoding=encoding))
    assert ply.format == encoding
    np.testing.assert_array_equal(ply.vertices, mesh.vertices.astype(np.float32))  # x, y, z are float
    np.testing.assert_array_equal(ply.faces, mesh.faces)
    for name, values in vertex:
        assert ply.vertex[name].dtype.str[1:] == values.dtype.str[1:]
        np.testing.assert_array_equal(ply.vertex[name], values)  # NaN thickness included
    np.testing.assert_array_equal(np.stack([ply.vertex[c] for c in ("red", "green", "blue", "alpha")], 1), colors)
    for name, values in face:
        np.testing.assert_array_equal(ply.face[name], values)


def test_the_binary_file_is_the_one_trimesh_wrote_but_for_the_comment():
    """Same properties, types, order and bytes as the trimesh export of before: every reader opens it as before."""
    for mesh in (fielded_sphere(), icosphere_mesh(subdivisions=1),
                 icosphere_mesh(subdivisions=1).with_fields(face={"region": np.arange(80, dtype=np.int64)})):
        ours = ply_file_bytes(mesh)
        before = mesh_to_trimesh(mesh).export(file_type="ply")
        assert ours.replace(b"comment written by cartpipe\n", b"comment https://github.com/mikedh/trimesh\n") == before


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_plyfile_and_vtk_open_every_encoding_the_writer_writes(tmp_path, encoding):
    from vtkmodules.vtkIOPLY import vtkPLYReader

    from tests.test_meshio import read_with_vtk, vtk_faces

    mesh = fielded_sphere()
    path = tmp_path / f"{encoding}.ply"
    path.write_bytes(ply_bytes(mesh.vertices, mesh.faces, [("thickness", mesh.vertex_fields["thickness"])],
                               [("region", mesh.face_fields["region"].astype(np.int32))], encoding=encoding))
    ply = plyfile.PlyData.read(str(path))
    assert ply.text == (encoding == "ascii")
    np.testing.assert_array_equal(ply["vertex"].data["thickness"], mesh.vertex_fields["thickness"])
    np.testing.assert_array_equal(np.vstack(ply["face"].data["vertex_indices"]), mesh.faces)
    np.testing.assert_array_equal(ply["face"].data["region"], mesh.face_fields["region"])
    polydata = read_with_vtk(vtkPLYReader, path)
    np.testing.assert_array_equal(vtk_faces(polydata)[0], mesh.faces)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_files_trimesh_writes_read_as_trimesh_reads_them(encoding):
    sphere = icosphere_mesh(subdivisions=3)
    tm = trimesh.Trimesh(sphere.vertices, sphere.faces, process=False)
    tm.vertex_attributes["depth"] = np.linspace(0, 1, len(sphere.vertices))
    tm.face_attributes["part"] = (np.arange(len(sphere.faces)) % 3).astype(np.int32)
    tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=np.full((len(sphere.vertices), 4), 200, np.uint8))
    assert_read_as_trimesh_reads(tm.export(file_type="ply", encoding=encoding))


@pytest.mark.parametrize("text", [False, True])
@pytest.mark.parametrize("byte_order", ["<", ">"])
@pytest.mark.parametrize("coordinate, count_type, index_type, index_name", [
    ("f4", "u1", "i4", "vertex_indices"), ("f8", "u1", "u4", "vertex_index"), ("i4", "i4", "i2", "vertex_indices"),
    ("u2", "u2", "u4", "vertex_indices"), ("i1", "i1", "i4", "vertex_index"), ("f8", "u4", "i4", "vertex_indices"),
])
def test_files_plyfile_writes_with_any_types_read_as_trimesh_reads_them(text, byte_order, coordinate, count_type,
                                                                         index_type, index_name):
    sphere, columns = sphere_columns("f8")
    scale = {"i4": 1000, "u2": 1000, "i1": 10}.get(coordinate, 1)
    columns = [(name, (values * scale + (12 if coordinate[0] == "u" else 0)).astype(coordinate))
               for name, values in columns]
    faces = sphere.faces[:120] if index_type == "i2" or count_type == "i1" else sphere.faces
    extra = [("nx", sphere.vertices[:, 0].astype("f4")), ("quality", np.arange(len(sphere.vertices), dtype="u2")),
             ("u", np.zeros(len(sphere.vertices), "f4")), ("t", np.ones(len(sphere.vertices), "f4"))]
    data = plyfile_bytes(columns[:1] + extra[:2] + columns[1:] + extra[2:], faces, text=text, byte_order=byte_order,
                         count_type=count_type, index_type=index_type, index_name=index_name,
                         face_columns=[("flags", np.arange(len(faces), dtype="i4"))], comments=["scanner Gelenk"])
    assert_read_as_trimesh_reads(data)


def test_ascii_values_pass_through_their_declared_type_as_in_trimesh():
    header = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty double y\nproperty int z\n"
              "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    data = (header + "0.1 0.1 1\n1.0000001 2.5 2\n3 0.3 7\n1e-3 4 -1\n3 0 1 2\n3 2 3 0\n").encode()
    assert_read_as_trimesh_reads(data)
    vertices, _, _, _ = _read_ply(data)
    assert vertices[0, 0] == float(np.float32(0.1)) != 0.1 and vertices[0, 1] == 0.1


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_ascii_layouts_read_as_trimesh_reads_them(newline):
    sphere = icosphere_mesh(subdivisions=1)
    lines = ["ply", "format ascii 1.0", "comment made by hand", "obj_info scanner 7", f"element vertex {sphere.n_vertices}",
             "property double x", "property double y", "property double z", f"element face {sphere.n_faces}",
             "property list uchar int vertex_indices", "end_header"]
    lines += ["\t".join(repr(float(c)) for c in v) + "  " for v in sphere.vertices]
    lines += ["3 " + " ".join(map(str, face)) for face in sphere.faces]
    data = (newline.join(lines) + newline * 3).encode()
    assert_read_as_trimesh_reads(data)


def test_every_synthetic_ply_reads_as_trimesh_reads_it():
    files = sorted(SYNTHETIC.rglob("*.ply"))
    assert len(files) >= 6
    for path in files:
        assert_read_as_trimesh_reads(path.read_bytes())


def test_real_joints_saved_as_ply_read_as_trimesh_reads_them(real_data):
    """Every real joint, written as PLY by trimesh (binary and ASCII), reads back exactly as trimesh reads it."""
    files = sorted(real_data.rglob("*.stl"))
    assert files
    for path in files:
        tm = trimesh.load(path, process=True)  # joined vertices, as cartpipe reads an STL
        for encoding in ("binary", "ascii"):
            assert_read_as_trimesh_reads(tm.export(file_type="ply", encoding=encoding))


def quad_file(encoding="ascii"):
    header = (f"ply\nformat {encoding} 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    return (header + "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n4 0 1 2 3\n3 1 4 2\n").encode()


@pytest.mark.parametrize("data, why", [
    (quad_file(), "polygons"),
    (quad_file().replace(b"element face 2\n", b"element edge 0\nproperty int vertex1\nelement face 2\n"), "edge element"),
    (quad_file().replace(b"format ascii 1.0\n", b"format ascii 1.0\ncomment TextureFile skin.png\n"), "texture"),
    (quad_file().replace(b"vertex_indices\n", b"vertex_indices\nproperty list uchar float texcoord\n"),
     "texture list"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     b"property float s\nproperty float t\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
     b"0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n", "texture coordinates"),
    (b"ply\ncomment first\nformat ascii 1.0\nend_header\n", "comment before the format line"),
    (quad_file().replace(b"\n1 0 0\n", b"\n1 0\n0\n"), "a vertex split over lines"),
    (quad_file().replace(b"2 0 0\n", b"2 0 0x\n"), "not a number"),
])
def test_other_layouts_are_left_to_trimesh(data, why):
    with pytest.raises(UnusualPly):
        parse_ply(data)


def test_polygons_are_triangulated_as_before(tmp_path):
    path = tmp_path / "quads.ply"
    path.write_bytes(quad_file())
    vertices, faces = read_mesh(path)
    expected_vertices, expected_faces = trimesh_arrays(quad_file())
    np.testing.assert_array_equal(faces, expected_faces)
    np.testing.assert_array_equal(vertices, expected_vertices)
    assert len(faces) == 3


def good_binary():
    sphere = icosphere_mesh(subdivisions=1)
    return ply_bytes(sphere.vertices, sphere.faces)


@pytest.mark.parametrize("name, data, words", [
    ("truncated.ply", good_binary()[:-5], "does not match the element counts"),
    ("padded.ply", good_binary() + b"\0\0", "does not match the element counts"),
    ("noend.ply", good_binary()[:good_binary().index(b"end_header")], "no end_header"),
    ("words.ply", quad_file().replace(b"3 1 4 2", b"3 1 4 two"), "not a readable PLY"),
    ("short.ply", quad_file().replace(b"3 1 4 2\n", b""), "before the 5 vertices and 2 faces its header declares"),
    ("shorter.ply", quad_file().replace(b"4 0 1 2 3\n", b"3 0 1 2\n").replace(b"3 1 4 2\n", b""), "truncated"),
    ("range.ply", ply_bytes(np.eye(3), [[0, 1, 7]]), "face indices out of range"),
    ("nan.ply", ply_bytes(np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]), [[0, 1, 2]]), "NaN or Inf"),
    ("nofaces.ply", ply_bytes(np.eye(3), np.zeros((0, 3), int)), "no faces"),
])
def test_broken_files_are_refused_with_the_file_named(tmp_path, name, data, words):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(MeshFileError) as info:
        read_mesh(path)
    assert words in str(info.value) and name in str(info.value)


def test_a_broken_ply_ends_the_run_with_exit_2_and_one_line(tmp_path):
    path = tmp_path / "cartilage.ply"
    path.write_bytes(good_binary()[:-100])
    completed = subprocess.run([sys.executable, "-m", "cartpipe", "run", "volume", f"cartilage={path}",
                                f"bone={SYNTHETIC / 'layer-clean' / 'bone.ply'}"],
                               capture_output=True, text=True, cwd=REPO, timeout=300)
    assert completed.returncode == 2, completed.stderr
    assert "Traceback" not in completed.stderr and "cartilage.ply" in completed.stderr


def test_field_names_a_ply_header_cannot_hold_are_refused(tmp_path):
    sphere = icosphere_mesh(subdivisions=0)
    colors = np.zeros((sphere.n_vertices, 4), dtype=np.uint8)
    for fields in ({"two words": np.zeros(sphere.n_vertices)}, {"x": np.zeros(sphere.n_vertices)},
                   {"color": colors, "red": np.zeros(sphere.n_vertices)}):
        with pytest.raises(MeshFileError, match="PLY properties"):
            write_mesh(sphere.with_fields(vertex=fields), tmp_path / "bad.ply")
    write_mesh(sphere.with_fields(vertex={"red": np.zeros(sphere.n_vertices)}), tmp_path / "red.ply")  # no colours


@pytest.mark.parametrize("pipeline, inputs, saved", [
    ("volume", {"cartilage": "layer-clean/cartilage.ply", "bone": "layer-clean/bone.ply"}, "closed.ply"),
    ("thickness", {"cartilage": "layer-clean/cartilage.ply", "bone": "layer-clean/bone.ply"}, "bone_thickness.ply"),
    ("contact", {"surface_a": "contact/surface_a.ply", "surface_b": "contact/surface_b.ply"}, "surface_a_gap.ply"),
])
def test_a_run_on_ply_files_never_imports_trimesh(tmp_path, pipeline, inputs, saved):
    """Reading and saving PLY files leaves trimesh unimported (importing it costs 0.6 s or more)."""
    out = tmp_path / "out"
    code, imported = trimesh_modules_after_run(["run", pipeline, *(f"{name}={SYNTHETIC / file}" for name, file in inputs.items()),
                                                "--out", str(out), "--json"])
    assert code == 0 and (out / saved).is_file()
    assert imported == []
