import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.values import Mesh
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.vertex_geometry import vertex_normals
from cartpipe.geometry.rigid_motion import RIGID_TOLERANCE
from cartpipe.kernels.transform import read_matrix, transform
from tests.conftest import grid_patch


def rigid_matrix(seed=0, translation=(12.5, -3.0, 840.0)):
    rotation, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    rotation *= np.sign(np.linalg.det(rotation))
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, translation
    return matrix


def write(path, matrix, delimiter=" ", header=""):
    np.savetxt(path, matrix, delimiter=delimiter, header=header, fmt="%.17g")
    return str(path)


def test_empty_matrix_is_the_identity(ctx):
    mesh = grid_patch(n=3)
    assert transform(ctx, mesh, matrix="", allow_scale=False) is mesh
    assert ctx.report["matrix"] == "identity"


@pytest.mark.parametrize("delimiter", [" ", ",", "\t", ";"])
def test_a_rigid_matrix_moves_vertices_and_keeps_label_fields_and_areas(ctx, tmp_path, delimiter):
    mesh = grid_patch(n=4, label="surface_b").with_fields(vertex={"gap": np.arange(25.0)})
    matrix = rigid_matrix()
    moved = transform(ctx, mesh, matrix=write(tmp_path / "pose.txt", matrix, delimiter, "loaded pose"),
                      allow_scale=False)
    assert np.allclose(moved.vertices, mesh.vertices @ matrix[:3, :3].T + matrix[:3, 3], atol=1e-12)
    assert moved.label == "surface_b" and np.array_equal(moved.vertex_fields["gap"], np.arange(25.0))
    assert np.allclose(triangle_areas(moved.vertices, moved.faces), triangle_areas(mesh.vertices, mesh.faces))
    # Normals turn with the mesh.
    assert np.allclose(vertex_normals(moved.vertices, moved.faces), vertex_normals(mesh.vertices, mesh.faces)
                       @ matrix[:3, :3].T)
    assert ctx.report["translation_mm"] == pytest.approx([12.5, -3.0, 840.0])
    assert "transform (pose.txt)" in moved.history


def test_a_rotation_printed_with_six_decimals_passes(ctx, tmp_path):
    path = tmp_path / "pose.csv"
    np.savetxt(path, rigid_matrix(3), delimiter=",", fmt="%.6f")
    transform(ctx, grid_patch(n=2), matrix=str(path), allow_scale=False)
    assert ctx.report["rigidity_error"] < RIGID_TOLERANCE


def test_a_scale_is_refused_unless_allowed(ctx, tmp_path):
    matrix = rigid_matrix()
    matrix[:3, :3] *= 1.001
    path = write(tmp_path / "scaled.txt", matrix)
    mesh = grid_patch(n=2)
    with pytest.raises(KernelError, match="not rigid"):
        transform(ctx, mesh, matrix=path, allow_scale=False)
    scaled = transform(ctx, mesh, matrix=path, allow_scale=True)
    assert scaled.to_trimesh().area == pytest.approx(mesh.to_trimesh().area * 1.001 ** 2)
    assert any("the area scales by 1.002" in w and "volume by 1.003" in w for w in ctx.warnings)


def test_an_allowed_mirror_keeps_the_normals_on_the_same_side(ctx, tmp_path):
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    mesh = grid_patch(n=3, z=5.0)  # normals +z
    mirrored = transform(ctx, mesh, matrix=write(tmp_path / "mirror.txt", mirror), allow_scale=True)
    # The surface now lies at z = -5 and its normals are the mirror image of +z (away from z = 0);
    # with the winding kept they would have turned to +z, towards the other side.
    assert np.allclose(mirrored.vertices[:, 2], -5.0)
    assert np.allclose(vertex_normals(mirrored.vertices, mirrored.faces), [0.0, 0.0, -1.0])


@pytest.mark.parametrize("text, message", [
    ("1 0 0\n0 1 0\n0 0 1\n", "a 4x4 matrix is needed"),
    ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n0 0 0 1\n", "a 4x4 matrix is needed"),
    ("1 0 0 0\n0 1 0 0\n0 0 1 0\n5 0 0 1\n", "looks transposed"),
    ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", "bottom row"),
    ("1 0 0 x\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "not a row of numbers"),
    ("1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "NaN"),
    ("", "no numbers"),
])
def test_malformed_matrix_files_are_refused_with_the_reason(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(KernelError, match=message):
        read_matrix(path)


def test_a_missing_file_is_a_kernel_error(tmp_path):
    with pytest.raises(KernelError, match="cannot read the matrix file"):
        read_matrix(tmp_path / "missing.txt")


def test_comments_and_blank_lines_are_ignored(tmp_path):
    path = tmp_path / "pose.txt"
    path.write_text("# from the photo targets\n\n1 0 0 5\n0 1 0 0\n\n0 0 1 0\n0 0 0 1\n")
    assert read_matrix(path)[:3, 3].tolist() == [5.0, 0.0, 0.0]


def test_a_transformed_mesh_is_a_new_object(ctx, tmp_path):
    mesh = grid_patch(n=2)
    before = mesh.vertices.copy()
    moved = transform(ctx, mesh, matrix=write(tmp_path / "pose.txt", rigid_matrix()), allow_scale=False)
    assert isinstance(moved, Mesh) and moved is not mesh
    assert np.array_equal(mesh.vertices, before)


@pytest.mark.parametrize("translation", [1e20, 1e308])
def test_a_matrix_moving_the_mesh_beyond_any_joint_is_refused(ctx, tmp_path, translation):
    # The load bound (1e7 mm) held only for the file: 1e308 then crashed the closest-point search (exit 1).
    matrix = np.eye(4)
    matrix[2, 3] = translation
    with pytest.raises(KernelError, match="reaches coordinates of .* a joint stays within"):
        transform(ctx, grid_patch(n=3), matrix=write(tmp_path / "far.txt", matrix), allow_scale=False)


def test_a_rotation_printed_with_four_decimals_is_taken_as_its_nearest_rotation(ctx, tmp_path):
    # A motion-capture fit or a rotation printed with 4-5 decimals is 1e-5 to 1e-4 off rigid: refused
    # before, with a hint to a param contact.yaml does not have. Now its R is the nearest rotation.
    path = tmp_path / "pose.txt"
    matrix = rigid_matrix(5)
    np.savetxt(path, matrix, fmt="%.4f")
    mesh = grid_patch(n=3)
    moved = transform(ctx, mesh, matrix=str(path), allow_scale=False)
    assert ctx.report["orthonormalised"] and ctx.report["orthonormalised_from_error"] > RIGID_TOLERANCE
    assert ctx.report["rigidity_error"] < 1e-12
    assert np.allclose(triangle_areas(moved.vertices, moved.faces), triangle_areas(mesh.vertices, mesh.faces))
    assert np.abs(moved.vertices - (mesh.vertices @ matrix[:3, :3].T + matrix[:3, 3])).max() < 2e-3
    # The same matrix on a mesh 846 mm from the origin (CT coordinates): its four decimals fix the pose
    # only to ~0.05 mm there, and replacing R moved the hip enough to read 266.6 mm^2 of contact for 352.9.
    far = Mesh.from_arrays(mesh.vertices + [846.0, -120.0, 60.0], mesh.faces)
    with pytest.raises(KernelError, match="moves it by up to"):
        transform(ctx, far, matrix=str(path), allow_scale=False)


def test_the_translation_is_read_in_its_units_and_a_mismatch_with_the_meshes_is_warned_about(ctx, tmp_path):
    # A knee in metres with its loaded pose in metres: the translation was read as mm, 1000 times too
    # small (contact 186.7 mm^2 for 202.2), with no word.
    matrix = rigid_matrix(translation=(0.0125, -0.003, 0.0))
    path = write(tmp_path / "pose_m.txt", matrix)
    mesh = grid_patch(n=2)
    moved = transform(ctx, mesh, matrix=path, allow_scale=False, units="m", mesh_units="m")
    assert np.allclose(moved.vertices, mesh.vertices @ matrix[:3, :3].T + [12.5, -3.0, 0.0], atol=1e-9)
    assert not ctx.warnings
    transform(ctx, mesh, matrix=path, allow_scale=False, units="mm", mesh_units="m")  # said: no word
    assert not ctx.warnings
    transform(ctx, mesh, matrix=path, allow_scale=False, units="", mesh_units="m")  # not said: read as mm
    assert len(ctx.warnings) == 1 and "transform_units=m" in ctx.warnings[0]


def test_an_allowed_shear_reports_the_area_it_changes(ctx, tmp_path):
    # A shear keeps det R = 1: "areas scale by about 1" while a hip cartilage's area went 10092.8 -> 10072.0.
    matrix = np.eye(4)
    matrix[0, 2] = 0.2
    mesh = grid_patch(n=4)
    mesh = Mesh.from_arrays(mesh.vertices + np.c_[np.zeros((mesh.n_vertices, 2)), mesh.vertices[:, :1]], mesh.faces)
    sheared = transform(ctx, mesh, matrix=write(tmp_path / "shear.txt", matrix), allow_scale=True)
    ratio = sheared.to_trimesh().area / mesh.to_trimesh().area
    assert abs(ratio - 1) > 0.01
    assert any(f"the area scales by {ratio:.6g}" in w for w in ctx.warnings), ctx.warnings


def test_a_printed_numpy_array_and_a_byte_order_mark_are_read(tmp_path):
    matrix = rigid_matrix(2)
    printed = tmp_path / "printed.txt"
    printed.write_text(np.array2string(matrix, precision=17, separator=", ", max_line_width=200))
    assert np.allclose(read_matrix(printed), matrix, atol=1e-12)
    marked = tmp_path / "marked.txt"
    marked.write_text("\ufeff" + "\n".join(" ".join(f"{x:.17g}" for x in row) for row in matrix), encoding="utf-8")
    assert np.allclose(read_matrix(marked), matrix, atol=1e-12)
