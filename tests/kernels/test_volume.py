import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.kernels.volume import volume
from tests.conftest import grid_patch, icosphere_mesh


def test_volume_of_a_sphere_converges_to_the_ball(ctx):
    coarse = volume(ctx, icosphere_mesh(radius=10, subdivisions=3))
    fine = volume(ctx, icosphere_mesh(radius=10, subdivisions=5))
    ball = 4 / 3 * np.pi * 1000
    assert abs(fine - ball) < abs(coarse - ball) and fine == pytest.approx(ball, rel=1e-3)


def test_volume_is_translation_invariant_far_from_the_origin():
    sphere = icosphere_mesh(subdivisions=3)
    far = sphere.vertices + 1e6
    assert enclosed_volume(far, sphere.faces) == pytest.approx(enclosed_volume(sphere.vertices, sphere.faces), rel=1e-9)


def test_open_mesh_is_refused_with_counts(ctx):
    with pytest.raises(KernelError, match="40 boundary edges"):
        volume(ctx, grid_patch(n=10))


def test_flipped_patch_is_refused(ctx):
    sphere = icosphere_mesh(subdivisions=2)
    faces = sphere.faces.copy()
    faces[:5] = faces[:5, ::-1]
    with pytest.raises(KernelError, match="inconsistent winding"):
        volume(ctx, sphere.replace(vertices=sphere.vertices, faces=faces))


def test_inside_out_sphere_warns_and_reports_magnitude(ctx):
    sphere = icosphere_mesh(subdivisions=2)
    inverted = sphere.replace(vertices=sphere.vertices, faces=sphere.faces[:, ::-1])
    assert volume(ctx, inverted) == pytest.approx(volume(ctx, sphere), rel=1e-12)
    assert any("inward-facing" in w for w in ctx.warnings)


def test_a_closed_surface_flattened_onto_a_plane_is_refused(ctx):
    sphere = icosphere_mesh(radius=10.0)
    flat = sphere.replace(vertices=sphere.vertices * [1.0, 1.0, 0.0])  # volume 0 with exit 0 before
    with pytest.raises(KernelError, match="encloses no volume"):
        volume(ctx, flat)
    assert volume(ctx, sphere) > 0
