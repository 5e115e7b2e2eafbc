"""The align_targets kernel: a scan moved through CSV targets, units, unmatched names and refusals."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cartpipe.errors import KernelError
from cartpipe.kernels.align_targets import align_targets
from cartpipe.kernels._support import read_targets
from tests.conftest import icosphere_mesh


def random_motion(seed):
    rng = np.random.default_rng(seed)
    return Rotation.random(random_state=rng).as_matrix(), rng.uniform(-200, 200, 3)


def targets(seed, count=12):
    """Targets on rods around a 60 mm specimen, as in Ateshian et al. 1991."""
    return np.random.default_rng(seed + 1000).uniform(-40, 40, (count, 3))


def write_csv(path, names, points, header=True):
    lines = (["name,x,y,z"] if header else []) + [
        ",".join(([name] if name is not None else []) + [repr(float(c)) for c in p]) for name, p in zip(names, points)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_kernel_moves_the_mesh_through_csv_targets_paired_by_name(ctx, tmp_path):
    rotation, translation = random_motion(11)
    moving = targets(11)
    names = [f"T{i}" for i in range(12)]
    fixed = moving @ rotation.T + translation
    order = np.random.default_rng(0).permutation(12)  # the files list the targets in different orders
    moving_csv = write_csv(tmp_path / "bone_targets.csv", names, moving)
    fixed_csv = write_csv(tmp_path / "cartilage_targets.csv", [names[i] for i in order], fixed[order])
    mesh = icosphere_mesh(radius=20, subdivisions=2, label="bone").with_fields(
        vertex={"thickness": np.arange(162.0)})
    moved, rms = align_targets(ctx, mesh, moving_csv=str(moving_csv), fixed_csv=str(fixed_csv), units="mm")
    assert np.allclose(moved.vertices, mesh.vertices @ rotation.T + translation, atol=1e-9)
    assert moved.label == "bone" and np.array_equal(moved.vertex_fields["thickness"], np.arange(162.0))
    assert np.array_equal(mesh.vertices, icosphere_mesh(radius=20, subdivisions=2).vertices)  # input untouched
    assert rms < 1e-9 and ctx.report["targets"] == 12


def test_kernel_in_metres_and_unmatched_names(ctx, tmp_path):
    moving = targets(4, count=5)
    names = ["a", "b", "c", "d", "e"]
    moving_csv = write_csv(tmp_path / "m.csv", names, moving / 1000.0, header=False)
    fixed_csv = write_csv(tmp_path / "f.csv", names[:4] + ["z"], (moving + [1.0, 0, 0]) / 1000.0)
    moved, rms = align_targets(ctx, icosphere_mesh(subdivisions=1), moving_csv=str(moving_csv),
                               fixed_csv=str(fixed_csv), units="m")
    assert rms < 1e-9 and ctx.report["targets"] == 4
    assert np.allclose(moved.vertices, icosphere_mesh(subdivisions=1).vertices + [1.0, 0, 0])
    assert any("e, z" in w for w in ctx.warnings)


def test_kernel_refuses_two_targets_with_a_clear_error(ctx, tmp_path):
    moving_csv = write_csv(tmp_path / "m.csv", [None, None], targets(0, count=2), header=False)
    with pytest.raises(KernelError, match="at least 3 non-collinear") as error:
        align_targets(ctx, icosphere_mesh(subdivisions=1), moving_csv=str(moving_csv),
                      fixed_csv=str(moving_csv), units="mm")
    assert "not on one line" in error.value.hint


def test_csv_rows_that_are_not_coordinates_are_reported(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("x,y,z\n1,2,3\n4,five,6\n")
    with pytest.raises(KernelError, match="row 3"):
        read_targets(path)
    path.write_text("# targets of specimen 7\n\n1,2,3\n4,5,6\n")
    names, points = read_targets(path)
    assert names is None and points.tolist() == [[1, 2, 3], [4, 5, 6]]


@pytest.mark.parametrize("value", ["NaN", "nan", "inf", "-Infinity", "1e308"])
def test_a_target_file_with_a_coordinate_that_is_no_number_is_refused_naming_the_row(tmp_path, value):
    # float() reads them all: a type I study printed an empty column and wrote NaN into its JSON, exit 0.
    path = tmp_path / "targets.csv"
    path.write_text(f"name,x,y,z\nT01,1.0,2.0,3.0\nT02,4.0,5.0,{value}\nT03,7.0,8.0,9.5\n")
    with pytest.raises(KernelError, match="row 3 .* not a finite number"):
        read_targets(path)
