"""rigid_fit: the least-squares rigid motion between matched targets, with noise, mirrors and too few targets."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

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
    # The best proper rotation cannot explain a mirror image: its residual is refused as no correspondence.
    with pytest.raises(ValueError, match="do not correspond"):
        rigid_fit(moving, mirrored)
    slightly = moving * [-1.0, 1.0, 1.0] * 0.02 + moving * 0.98  # nearly the same set: a proper rotation
    R, _, _ = rigid_fit(moving, slightly)
    assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3))


def test_point_sets_in_other_units_or_order_are_refused():
    moving = targets(3)
    with pytest.raises(ValueError, match="same units"):
        rigid_fit(moving, moving / 1000.0)  # the fixed targets in metres
    with pytest.raises(ValueError, match="do not correspond"):
        rigid_fit(moving, moving[::-1] + 5.0)  # the same points listed in another order


def test_two_targets_are_refused():
    with pytest.raises(ValueError, match="2 targets cannot fix"):
        rigid_fit(targets(0, count=2), targets(0, count=2))


def test_collinear_targets_are_refused():
    line = np.outer(np.linspace(0, 50, 6), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="collinear"):
        rigid_fit(line, line + 1.0)


def test_noisy_targets_nearly_on_a_line_are_refused():
    # Six targets on an 80 mm line with 0.05 mm digitising noise: the fit's residual (0.06 mm)
    # looked excellent while the mesh landed 27 mm off (the rotation about the line is free).
    rng = np.random.default_rng(0)
    line = np.column_stack([np.linspace(0, 80, 6), np.zeros(6), np.zeros(6)])
    rotation = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    moved = line @ rotation.T + [5.0, 6.0, 7.0]
    with pytest.raises(ValueError, match="nearly on a line"):
        rigid_fit(line + rng.normal(0, 0.05, line.shape), moved + rng.normal(0, 0.05, line.shape))
    # Noise-free, the same near-line fixes the rotation exactly: accepted.
    near = line + [[0, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3], [0, 0, 0], [0, -1e-3, 0], [0, 0, 0]]
    R, t, rms = rigid_fit(near, near @ rotation.T + [5.0, 6.0, 7.0])
    assert np.allclose(R, rotation, atol=1e-6) and rms < 1e-9
    # Spread in two directions, the same noise is harmless.
    spread = rng.uniform(0, 80, (12, 3))
    R, _, rms = rigid_fit(spread + rng.normal(0, 0.05, spread.shape),
                          spread @ rotation.T + [5.0, 6.0, 7.0] + rng.normal(0, 0.05, spread.shape))
    assert np.degrees(np.arccos((np.trace(R @ rotation.T) - 1) / 2)) < 0.2 and rms < 0.2
