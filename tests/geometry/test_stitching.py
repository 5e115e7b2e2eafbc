"""Tests of cartpipe.geometry.stitching: Algorithm 1 (recursive_stitch) and stitch_surfaces."""

import time

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cartpipe.geometry.stitching import manifold_status, recursive_stitch, stitch_surfaces
from cartpipe.geometry.topology import edge_report
from cartpipe.values import Mesh


def circle(radius, count, phase=0.0, z=0.0):
    angle = phase + np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    return np.c_[radius * np.cos(angle), radius * np.sin(angle), np.full(count, z)]


def greedy_stitch(points_p, points_r):
    """The greedy strip of Grabner's Fig. 7, as a reference: always take the shorter next rung."""
    n, m = len(points_p), len(points_r)
    start_r = int(np.argmin(np.linalg.norm(points_r - points_p[0], axis=1)))
    triangles, i, j = [], 0, 0
    while i < n or j < m:
        p, p_next = i % n, (i + 1) % n
        r, r_next = (start_r + j) % m, (start_r + j + 1) % m
        advance_p = j == m or (i < n and np.linalg.norm(points_p[p_next] - points_r[r])
                               <= np.linalg.norm(points_p[p] - points_r[r_next]))
        if advance_p:
            triangles.append([p_next, p, n + r])
            i += 1
        else:
            triangles.append([n + r, n + r_next, p])
            j += 1
    return np.array(triangles)


def signed_z_areas(points, triangles):
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return 0.5 * np.cross(b - a, c - a)[:, 2]


def polygon_area(points):
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def assert_strip_uses_every_border_edge_once(strip, n, m):
    """P edges walked backwards once, R edges (indices n..n+m-1) forwards once, nothing else."""
    directed = np.concatenate([strip[:, [0, 1]], strip[:, [1, 2]], strip[:, [2, 0]]])
    p_edges = {(int(a), int(b)) for a, b in directed if a < n and b < n}
    r_edges = {(int(a), int(b)) for a, b in directed if a >= n and b >= n}
    assert p_edges == {((i + 1) % n, i) for i in range(n)}
    assert r_edges == {(n + i, n + (i + 1) % m) for i in range(m)}
    assert len(strip) == n + m


def fan_caps(n, m):
    """Caps closing a strip: P's border walked forwards, R's backwards (centres n + m, n + m + 1)."""
    i, j = np.arange(n), np.arange(m)
    top = np.c_[i, (i + 1) % n, np.full(n, n + m)]
    bottom = np.c_[n + (j + 1) % m, n + j, np.full(m, n + m + 1)]
    return np.r_[top, bottom]


# -- Algorithm 1 on hand-built pairs --------------------------------------------------------

def test_fig7_case_greedy_folds_the_strip_and_recursive_subdivision_does_not():
    # An outer polygon with a spike (vertices 6-8 far out) around a dense inner circle,
    # in one plane: the strip must tile the annulus. Greedy stitching gets stuck at the
    # vertex before the spike (Fig. 7) and fans it across, folding triangles over.
    outer = circle(1.3, 24)
    outer[6:9, :2] *= 3.0 / 1.3
    inner = circle(1.0, 96, phase=0.01)
    points = np.r_[outer, inner]
    annulus = polygon_area(outer) - polygon_area(inner)

    greedy = signed_z_areas(points, greedy_stitch(outer, inner))
    assert np.count_nonzero(greedy > 0) > 10 and np.count_nonzero(greedy < 0) > 10
    assert np.abs(greedy).sum() > 2 * annulus

    strip = recursive_stitch(outer, inner)
    assert_strip_uses_every_border_edge_once(strip, 24, 96)
    recursive = signed_z_areas(points, strip)
    assert np.all(recursive < 0)  # one orientation throughout: no fold
    assert -recursive.sum() == pytest.approx(annulus, rel=1e-12)


def test_equal_polygons_are_joined_by_quads_over_the_shorter_diagonal():
    # R turned forwards by a tenth of a step: diagonal P[i+1]-R[i] is shorter than P[i]-R[i+1].
    top = circle(1.0, 8, z=1.0)
    bottom = circle(1.0, 8, phase=0.1 * 2 * np.pi / 8)
    strip = recursive_stitch(top, bottom)
    assert_strip_uses_every_border_edge_once(strip, 8, 8)
    rungs = {(int(min(a, b)), int(max(a, b)) - 8) for t in strip
             for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])) if (a < 8) != (b < 8)}
    assert rungs == {(i, i) for i in range(8)} | {((i + 1) % 8, i) for i in range(8)}


@pytest.mark.parametrize("n, m", [(3, 3), (3, 5), (5, 3), (3, 17), (40, 7)])
def test_small_and_unbalanced_polygons(n, m):
    strip = recursive_stitch(circle(1.0, n, z=1.0), circle(1.2, m))
    assert_strip_uses_every_border_edge_once(strip, n, m)


def test_strip_starts_at_the_closest_pair():
    top = circle(1.0, 30, z=0.1)
    bottom = circle(1.0, 40, phase=0.3)
    bottom[17] = top[11] - [0, 0, 0.01]  # the unique closest pair
    strip = recursive_stitch(top, bottom)
    assert any({11, 30 + 17} <= set(map(int, t)) for t in strip)


def test_twenty_thousand_vertex_borders_close_fast_and_deep_recursion_is_no_issue():
    n, m = 20000, 15000
    strip_start = time.perf_counter()
    strip = recursive_stitch(circle(10.0, n, z=1.0), circle(10.5, m, phase=1e-4))
    seconds = time.perf_counter() - strip_start
    assert_strip_uses_every_border_edge_once(strip, n, m)
    caps = fan_caps(n, m)
    points = np.r_[circle(10.0, n, z=1.0), circle(10.5, m, phase=1e-4), [[0, 0, 1.0], [0, 0, 0]]]
    faces = np.r_[strip, caps]
    assert edge_report(faces).is_closed_oriented_manifold
    assert manifold_status(points, faces) == (None, 0)
    assert seconds < 2.0


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 120), st.integers(3, 120), st.integers(0, 2**32 - 1))
@example(3, 3, 1)  # a vertex close to the whole other triangle: the strip must not wrap over the cut
def test_random_star_shaped_pairs_close_into_a_manifold(n, m, seed):
    rng = np.random.default_rng(seed)

    def star(count, z):
        angle = np.sort(rng.uniform(0, 2 * np.pi, count))
        radius = rng.uniform(0.5, 2.0, count)
        return np.c_[radius * np.cos(angle), radius * np.sin(angle), np.full(count, z)]

    top, bottom = star(n, rng.uniform(0.05, 2.0)), star(m, 0.0)
    strip = recursive_stitch(top, bottom)
    assert_strip_uses_every_border_edge_once(strip, n, m)
    faces = np.r_[strip, fan_caps(n, m)]
    assert edge_report(faces).is_closed_oriented_manifold


# -- Closing two surfaces -----------------------------------------------------------------

def spherical_cap(radius, half_angle_deg, subdivisions, label, rotate=None):
    """An icosphere cap around +z, normals outwards; optionally randomly rotated before cutting."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    vertices = sphere.vertices if rotate is None else sphere.vertices @ rotate.T
    centroid = vertices[sphere.faces].mean(axis=1)
    keep = centroid[:, 2] > np.linalg.norm(centroid, axis=1) * np.cos(np.radians(half_angle_deg))
    return Mesh.from_arrays(vertices, sphere.faces, label=label).submesh(keep)


def rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_cube_from_two_squares():
    square = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    loop = np.array([0, 1, 2, 3])
    cube = stitch_surfaces(square + [0, 0, 1], faces, loop, square, faces, loop)
    assert cube.second_flipped and not cube.inverted
    assert cube.volume == pytest.approx(1.0)
    assert edge_report(cube.faces).is_closed_oriented_manifold
