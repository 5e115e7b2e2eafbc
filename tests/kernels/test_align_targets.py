import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cartpipe.errors import KernelError
from cartpipe.kernels.align_targets import align_targets
from cartpipe.kernels._support import read_targets
from cartpipe.geometry.rigid_fit import rigid_fit
from tests.conftest import icosphere_mesh

NOISE_MM = 0.05


def random_motion(seed):
    rng = np.random.default_rng(seed)
    return Rotation.random(random_state=rng).as_matrix(), rng.uniform(-200, 200, 3)


def targets(seed, count=12):
    """Targets on rods around a 60 mm specimen, as in Ateshian et al. 1991."""
    return np.random.default_rng(seed + 1000).uniform(-40, 40, (count, 3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_random_motion_from_twelve_noisy_targets(seed):
    rotation, translation = random_motion(seed)
    moving = targets(seed)
    noise = np.random.default_rng(seed + 7).normal(0, NOISE_MM, moving.shape)
    fixed = moving @ rotation.T + translation + noise
    R, t, rms = rigid_fit(moving, fixed)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Points of the specimen land within the noise of one target (3D: NOISE_MM * sqrt 3) of their place.
    specimen = icosphere_mesh(radius=30, subdivisions=2).vertices
    error = np.linalg.norm((specimen @ R.T + t) - (specimen @ rotation.T + translation), axis=1)
    assert error.max() < NOISE_MM * np.sqrt(3) and np.sqrt(np.mean(error**2)) < NOISE_MM
    # The residual is the noise (3 coordinates, 6 parameters fitted from 36 numbers).
    assert rms == pytest.approx(NOISE_MM * np.sqrt(3 * (12 - 2) / 12), rel=0.35)


def test_noise_free_targets_fit_exactly():
    rotation, translation = random_motion(5)
    moving = targets(5, count=3)
    R, t, rms = rigid_fit(moving, moving @ rotation.T + translation)
    assert np.allclose(R, rotation, atol=1e-12) and np.allclose(t, translation, atol=1e-9) and rms < 1e-9


def test_a_mirror_image_never_gives_a_reflection():
    moving = targets(3)
    mirrored = moving * [-1.0, 1.0, 1.0]
    R, _, rms = rigid_fit(moving, mirrored)
    assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3))
    assert rms > 1.0  # the best proper rotation cannot explain a mirror image


def test_two_targets_are_refused():
    with pytest.raises(ValueError, match="2 targets cannot fix"):
        rigid_fit(targets(0, count=2), targets(0, count=2))


def test_collinear_targets_are_refused():
    line = np.outer(np.linspace(0, 50, 6), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="collinear"):
        rigid_fit(line, line + 1.0)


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
