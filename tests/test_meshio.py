"""Mesh reading and writing: every format, the .iv reader, and clear errors for broken files."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import plyfile
import pytest
import trimesh
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkCommand
from vtkmodules.vtkIOPLY import vtkPLYReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from cartpipe.errors import MeshFileError
from cartpipe.meshio import read_inventor, read_mesh, write_mesh
from cartpipe.values import Mesh
from tests.conftest import REPO, icosphere_mesh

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


def read_with_vtk(reader_class, path):
    """Read ``path`` with a VTK reader; fails on any VTK error or warning (the old int64 PLY printed thousands)."""
    reader = reader_class()
    messages = []
    for event in (vtkCommand.ErrorEvent, vtkCommand.WarningEvent):
        reader.AddObserver(event, lambda obj, name, *_: messages.append(name))
    reader.SetFileName(str(path))
    reader.Update()
    assert not messages and reader.GetErrorCode() == 0, f"{reader_class.__name__} on {path}: {messages}"
    return reader.GetOutput()


def vtk_arrays(data):
    return {data.GetArrayName(i): vtk_to_numpy(data.GetArray(i)) for i in range(data.GetNumberOfArrays())}


def vtk_faces(polydata):
    cells = polydata.GetPolys()
    return vtk_to_numpy(cells.GetConnectivityArray()).reshape(-1, 3), vtk_to_numpy(cells.GetOffsetsArray())


def fielded_sphere():
    """A sphere carrying fields of every kind a kernel makes: float, int64 index, bool, vector, face int, colours."""
    sphere = icosphere_mesh(subdivisions=2)
    n, m = sphere.n_vertices, sphere.n_faces
    thickness = np.linspace(0.0, 3.0, n)
    thickness[::7] = np.nan  # rays that missed
    colors = np.zeros((n, 4), dtype=np.uint8)
    colors[:, 0], colors[:, 1], colors[:, 3] = np.arange(n) % 256, 7, 255
    return sphere.with_fields(
        vertex={"thickness": thickness, "closest_face": np.arange(n, dtype=np.int64)[::-1].copy(),
                "closest_on_boundary": np.arange(n) % 3 == 0,
                "closest_point": np.arange(3 * n, dtype=np.float64).reshape(n, 3) / 7.0, "color": colors},
        face={"region": (np.arange(m) % 4).astype(np.int64), "face_area": np.full(m, 0.25)})


def test_ply_uses_only_ply_types_and_opens_in_plyfile_and_vtk(tmp_path):
    mesh = fielded_sphere()
    path = tmp_path / "fields.ply"
    write_mesh(mesh, path)
    header = path.read_bytes().split(b"end_header")[0].decode()
    assert "int64" not in header and "uint64" not in header
    ply = plyfile.PlyData.read(str(path))
    vertex, face = ply["vertex"].data, ply["face"].data
    assert vertex["closest_face"].dtype == np.int32 and vertex["closest_on_boundary"].dtype == np.uint8
    np.testing.assert_array_equal(vertex["thickness"], mesh.vertex_fields["thickness"])  # NaN == NaN here
    np.testing.assert_array_equal(vertex["closest_face"], mesh.vertex_fields["closest_face"])
    np.testing.assert_array_equal(vertex["closest_on_boundary"], mesh.vertex_fields["closest_on_boundary"])
    np.testing.assert_array_equal(vertex["closest_point_1"], mesh.vertex_fields["closest_point"][:, 1])
    np.testing.assert_array_equal(np.stack([vertex[c] for c in ("red", "green", "blue", "alpha")], axis=1),
                                  mesh.vertex_fields["color"])
    np.testing.assert_array_equal(np.vstack(face["vertex_indices"]), mesh.faces)
    np.testing.assert_array_equal(face["region"], mesh.face_fields["region"])
    np.testing.assert_array_equal(face["face_area"], mesh.face_fields["face_area"])
    # vtkPLYReader (ParaView, 3D Slicer) reads geometry and colours, never other properties.
    polydata = read_with_vtk(vtkPLYReader, path)
    np.testing.assert_allclose(vtk_to_numpy(polydata.GetPoints().GetData()), mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(vtk_faces(polydata)[0], mesh.faces)
    colours = vtk_arrays(polydata.GetPointData())["RGBA"]
    np.testing.assert_array_equal(colours, mesh.vertex_fields["color"])


def test_vtp_carries_every_field_as_point_and_cell_data(tmp_path):
    mesh = fielded_sphere()
    path = tmp_path / "fields.vtp"
    write_mesh(mesh, path)
    polydata = read_with_vtk(vtkXMLPolyDataReader, path)
    np.testing.assert_array_equal(vtk_to_numpy(polydata.GetPoints().GetData()), mesh.vertices)  # float64, exact
    faces, offsets = vtk_faces(polydata)
    np.testing.assert_array_equal(faces, mesh.faces)
    assert offsets.tolist() == list(range(0, 3 * mesh.n_faces + 1, 3))
    points, cells = vtk_arrays(polydata.GetPointData()), vtk_arrays(polydata.GetCellData())
    assert set(points) == set(mesh.vertex_fields) and set(cells) == set(mesh.face_fields)
    for name, values in mesh.vertex_fields.items():
        np.testing.assert_array_equal(points[name], np.asarray(values).astype(points[name].dtype), err_msg=name)
    assert points["closest_point"].shape == (mesh.n_vertices, 3) and points["color"].shape == (mesh.n_vertices, 4)
    assert points["closest_on_boundary"].dtype == np.uint8
    for name, values in mesh.face_fields.items():
        np.testing.assert_array_equal(cells[name], values, err_msg=name)


def test_a_mesh_without_fields_writes_a_valid_vtp(tmp_path):
    sphere = icosphere_mesh(subdivisions=0)
    write_mesh(sphere, tmp_path / "bare.vtp")
    polydata = read_with_vtk(vtkXMLPolyDataReader, tmp_path / "bare.vtp")
    assert polydata.GetNumberOfPoints() == sphere.n_vertices and polydata.GetNumberOfCells() == sphere.n_faces


@pytest.mark.parametrize("values, words", [
    (np.full(12, 2**40, dtype=np.int64), "outside the 32-bit range"),
    (np.array(["a"] * 12), "cannot store"),
])
def test_fields_no_mesh_file_can_hold_are_refused(tmp_path, values, words):
    mesh = icosphere_mesh(subdivisions=0).with_fields(vertex={"label": values})
    for suffix in (".ply", ".vtp"):
        with pytest.raises(MeshFileError, match=words):
            write_mesh(mesh, tmp_path / f"bad{suffix}")


def test_the_knee_thickness_files_open_in_plyfile_and_vtk_with_the_thickness_field(tmp_path, real_data):
    knee = real_data / "knee-lenhart2015"
    out = tmp_path / "out"
    completed = subprocess.run(
        [sys.executable, "-m", "cartpipe", "run", str(REPO / "pipelines" / "thickness.yaml"),
         f"cartilage={knee / 'lenhart2015-R-patella-cartilage.stl'}", f"bone={knee / 'lenhart2015-R-patella-bone.stl'}",
         "--set", "units=m", "--out", str(out), "--json"], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert completed.returncode == 0, completed.stderr
    results = json.loads(completed.stdout)["results"]
    ply = plyfile.PlyData.read(str(out / "bone_thickness.ply"))
    thickness = np.asarray(ply["vertex"].data["thickness"])
    # The statistics recomputed from the file alone: the unweighted mean and the hit count.
    assert np.nanmean(thickness) == pytest.approx(results["thickness_mean"]["value"], rel=1e-12)
    # Rays are cast from the bone under the cartilage footprint only; the rest of the bone is NaN.
    rays, misses = results["thickness_rays"]["value"], results["thickness_miss_fraction"]["value"]
    assert np.isfinite(thickness).sum() == round(rays * (1 - misses / 100)) <= thickness.size
    from_ply = read_with_vtk(vtkPLYReader, out / "bone_thickness.ply")
    assert from_ply.GetNumberOfPoints() == thickness.size and from_ply.GetNumberOfCells() == len(ply["face"].data)
    from_vtp = read_with_vtk(vtkXMLPolyDataReader, out / "bone_thickness.vtp")
    np.testing.assert_array_equal(vtk_arrays(from_vtp.GetPointData())["thickness"], thickness)
    np.testing.assert_allclose(vtk_to_numpy(from_vtp.GetPoints().GetData()),
                               vtk_to_numpy(from_ply.GetPoints().GetData()), atol=1e-4)


@pytest.mark.parametrize("suffix", [".ply", ".vtp", ".stl", ".obj", ".off"])
def test_every_written_format_reads_back_with_the_same_geometry(tmp_path, suffix):
    from vtkmodules.vtkIOGeometry import vtkOBJReader, vtkSTLReader

    mesh = fielded_sphere()
    path = tmp_path / f"sphere{suffix}"
    write_mesh(mesh, path)
    vtk_reader = {".ply": vtkPLYReader, ".vtp": vtkXMLPolyDataReader, ".stl": vtkSTLReader,
                  ".obj": vtkOBJReader}.get(suffix)
    if suffix != ".vtp":  # cartpipe reads every format it writes but .vtp
        vertices, faces = read_mesh(path)
        assert len(faces) == mesh.n_faces and len(vertices) == mesh.n_vertices
        assert abs(trimesh.Trimesh(vertices, faces).area - mesh.to_trimesh().area) < 1e-3
    if vtk_reader is not None:
        polydata = read_with_vtk(vtk_reader, path)
        assert polydata.GetNumberOfCells() == mesh.n_faces
        area = trimesh.Trimesh(vtk_to_numpy(polydata.GetPoints().GetData()), vtk_faces(polydata)[0]).area
        assert area == pytest.approx(mesh.to_trimesh().area, rel=1e-5)


def _text_exports(mesh):
    """The sphere as trimesh writes it in each text format whose counts can be checked."""
    return {".off": trimesh.exchange.off.export_off(mesh).encode(),
            ".ply": trimesh.exchange.ply.export_ply(mesh, encoding="ascii"),
            ".stl": trimesh.exchange.stl.export_stl_ascii(mesh).encode()}


@pytest.mark.parametrize("suffix", [".off", ".ply", ".stl"])
def test_text_files_cut_short_are_refused_not_read_as_smaller_meshes(tmp_path, suffix):
    # trimesh reads what it can: a cut file was a smaller mesh (and a smaller volume), exit 0.
    mesh = trimesh.creation.icosphere(subdivisions=3)
    data = _text_exports(mesh)[suffix]
    whole, cut = tmp_path / f"whole{suffix}", tmp_path / f"cut{suffix}"
    whole.write_bytes(data)
    # Cut at a line end in the face list, so that every line left reads.
    cut.write_bytes(data[:data.rfind(b"\n", 0, int(0.8 * len(data))) + 1])
    assert len(read_mesh(whole)[1]) == len(mesh.faces)
    with pytest.raises(MeshFileError, match="truncated|incomplete|not a complete") as refused:
        read_mesh(cut)
    assert str(cut) in str(refused.value)


@pytest.mark.parametrize("suffix", [".off", ".ply"])
def test_headers_declaring_fewer_faces_than_the_file_holds_are_refused(tmp_path, suffix):
    mesh = trimesh.creation.icosphere(subdivisions=3)
    text = _text_exports(mesh)[suffix].decode()
    n = len(mesh.faces)
    text = (text.replace(f"element face {n}", f"element face {n // 2}") if suffix == ".ply"
            else text.replace(f"{len(mesh.vertices)} {n} ", f"{len(mesh.vertices)} {n // 2} ", 1))
    path = tmp_path / f"half{suffix}"
    path.write_text(text)
    with pytest.raises(MeshFileError, match="header declares"):
        read_mesh(path)


def test_obj_vertices_with_two_coordinates_are_refused(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=3)
    text = trimesh.exchange.obj.export_obj(mesh)
    first = next(line for line in text.splitlines() if line.startswith("v "))
    two = tmp_path / "two.obj"
    two.write_text(text.replace(first, "v 1 2", 1))  # trimesh then gives every vertex 2 coordinates (exit 1 before)
    with pytest.raises(MeshFileError, match="2 coordinates, not 3"):
        read_mesh(two)


def test_a_ply_format_that_does_not_exist_is_named(tmp_path):
    # trimesh read the vertices of a "binary_middle_endian" file and it was refused as "a point cloud?".
    mesh = trimesh.creation.icosphere(subdivisions=2)
    text = trimesh.exchange.ply.export_ply(mesh, encoding="ascii").replace(b"format ascii", b"format binary_middle_endian")
    path = tmp_path / "odd.ply"
    path.write_bytes(text)
    with pytest.raises(MeshFileError, match="PLY format is 'binary_middle_endian'"):
        read_mesh(path)


def test_an_upper_case_ascii_stl_is_whole(tmp_path):
    # The end and count checks read the keywords in any case, as both STL readers do.
    mesh = trimesh.creation.icosphere(subdivisions=2)
    text = trimesh.exchange.stl.export_stl_ascii(mesh).upper().replace("E+", "e+").replace("E-", "e-")
    path = tmp_path / "upper.stl"
    path.write_text(text)
    assert len(read_mesh(path)[1]) == len(mesh.faces)
    path.write_text(text.rsplit("ENDSOLID", 1)[0])  # cut at the last facet's end: no ENDSOLID
    with pytest.raises(MeshFileError, match="no endsolid line"):
        read_mesh(path)


def far_layer(shift):
    """The bundled layer-scan cartilage (0.36 mm edges) moved ``shift`` mm from the origin."""
    vertices, faces = read_mesh(REPO / "data" / "synthetic" / "layer-scan" / "cartilage.ply")
    return vertices + shift, faces


@pytest.mark.parametrize("shift, words", [(3e5, "steps of 0.0312, 9 %"), (9e6, "steps of 1, 100 %")])
def test_float32_files_far_from_the_origin_are_refused_not_measured_as_their_rounding(tmp_path, shift, words):
    """At 9e6 mm float32 rounds to 1 mm steps: the area read +41.5 % (most edges collapse to 0, which must
    not hide it); at 3e5 mm, 0.03 mm steps: +0.13 %, and every vertex up to 0.016 mm off."""
    vertices, faces = far_layer(shift)
    path = tmp_path / "far.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    with pytest.raises(MeshFileError, match="float32 coordinates") as error:
        read_mesh(path)
    assert words in str(error.value) and "far.stl" in str(error.value) and "double-precision" in error.value.hint
    # A PLY of float32 properties is judged the same; one of doubles keeps the coordinates.
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              + "".join(f"property {{0}} {axis}\n" for axis in "xyz")
              + f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    rows = np.empty(len(faces), dtype=[("n", "u1"), ("f", "<i4", 3)])
    rows["n"], rows["f"] = 3, faces
    for kind, code in (("float", "<f4"), ("double", "<f8")):
        (tmp_path / f"{kind}.ply").write_bytes(header.format(kind).encode() + vertices.astype(code).tobytes()
                                               + rows.tobytes())
    with pytest.raises(MeshFileError, match="float32 coordinates"):
        read_mesh(tmp_path / "float.ply")
    read, _ = read_mesh(tmp_path / "double.ply")
    assert np.array_equal(read, vertices)


def test_float32_rounding_below_the_limit_is_read(tmp_path):
    """At 1e5 mm float32 steps are 0.0078 mm, 2 % of an edge: the area moves by 0.002 %, the file is read."""
    vertices, faces = far_layer(1e5)
    path = tmp_path / "near.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    read, read_faces = read_mesh(path)
    assert len(read_faces) == len(faces)
    area = trimesh.Trimesh(read, read_faces, process=False).area
    assert area == pytest.approx(trimesh.Trimesh(vertices, faces, process=False).area, rel=1e-4)


def test_a_far_float32_file_stops_the_pipeline_with_exit_2_naming_the_load_step(tmp_path):
    vertices, faces = far_layer(3e5)
    path = tmp_path / "far_cartilage.stl"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    run = subprocess.run([sys.executable, "-m", "cartpipe", "run", str(REPO / "pipelines" / "area.yaml"), str(path),
                          "--out", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    assert "step 1 (load)" in run.stderr and "far_cartilage.stl" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_an_ascii_stl_or_a_stray_vertex_far_away_is_not_judged_as_float32(tmp_path):
    """An ASCII STL holds decimals, not float32; an unreferenced vertex 4e5 mm away rounds nothing measured."""
    vertices, faces = far_layer(3e5)
    path = tmp_path / "far_ascii.stl"
    path.write_bytes(trimesh.Trimesh(vertices, faces, process=False).export(file_type="stl_ascii").encode())
    read, read_faces = read_mesh(path)
    assert len(read_faces) == len(faces)
    near, near_faces = far_layer(0.0)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(near) + 1}\n"
              + "".join(f"property float {axis}\n" for axis in "xyz")
              + f"element face {len(near_faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    rows = np.empty(len(near_faces), dtype=[("n", "u1"), ("f", "<i4", 3)])
    rows["n"], rows["f"] = 3, near_faces
    stray = np.vstack([near, [[4e5, 0.0, 0.0]]]).astype("<f4")
    (tmp_path / "stray.ply").write_bytes(header.encode() + stray.tobytes() + rows.tobytes())
    assert len(read_mesh(tmp_path / "stray.ply")[1]) == len(near_faces)
