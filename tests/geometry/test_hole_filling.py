"""Tests of cartpipe.geometry.hole_filling's building blocks (the whole filler: tests/kernels/test_fill_holes.py)."""

import numpy as np

from cartpipe.geometry.hole_filling.height_field import fit_height_field
from cartpipe.geometry.hole_filling.polygons import corner_angles, polygon_is_simple


def test_height_field_recovers_a_quadric_at_the_lowest_exact_degree():
    u, v = np.meshgrid(np.linspace(-2, 2, 15), np.linspace(-2, 2, 15))
    points = np.c_[u.ravel(), v.ravel(), 0.1 * u.ravel() ** 2 + 0.05 * v.ravel() ** 2 + 3.0]
    field = fit_height_field(points, np.array([0.0, 0.0, -1.0]), 4)
    assert field.frame[2] @ [0, 0, -1] > 0.999999
    assert field.residual < 1e-12 and field.degree == 2
    lifted = field.lift(field.to_plane(points)[:, :2])
    assert np.abs(lifted - points).max() < 1e-12


def test_polygon_simplicity():
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    assert polygon_is_simple(square) and polygon_is_simple(square[::-1])
    assert not polygon_is_simple(np.array([[0.0, 0], [1, 1], [1, 0], [0, 1]]))  # bow tie
    assert not polygon_is_simple(np.array([[0.0, 0], [2, 0], [1, 0], [1, 1]]))  # folds back on itself
    assert not polygon_is_simple(np.array([[0.0, 0], [2, 0], [2, 2], [1, 0], [0, 2]]))  # touches an edge
    assert not polygon_is_simple(np.array([[0.0, 0], [1, 0], [1, 1], [1, 0]]))  # repeated vertex


def test_corner_angles_sum_to_pi():
    points = np.random.default_rng(2).normal(size=(30, 3))
    triangles = np.random.default_rng(3).choice(30, size=(50, 3), replace=True)
    triangles = triangles[(triangles[:, 0] != triangles[:, 1]) & (triangles[:, 1] != triangles[:, 2])
                          & (triangles[:, 0] != triangles[:, 2])]
    assert np.allclose(corner_angles(points, triangles).sum(axis=1), np.pi)
