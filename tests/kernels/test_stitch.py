import time

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cartpipe.errors import KernelError
from cartpipe.values import Mesh
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.topology import edge_report
from cartpipe.kernels.stitch import manifold_status, recursive_stitch, stitch, stitch_surfaces
from cartpipe.geometry.enclosed_volume import enclosed_volume
from tests.conftest import grid_patch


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


def test_concentric_caps_give_the_shell_volume(ctx):
    # Same cut cone for both caps (independent meshes): the closed shell is the cap
    # sector between radii 20 and 22 up to the chords of the two borders.
    cartilage = spherical_cap(22.0, 40.0, 6, "cartilage", rotate=rotation(1))
    bone = spherical_cap(20.0, 40.0, 5, "bone", rotate=rotation(2))
    closed, cartilage_area, bone_area = stitch(ctx, cartilage, bone)
    assert closed.label == "closed" and not ctx.warnings
    assert edge_report(closed.faces).is_closed_oriented_manifold
    volume = enclosed_volume(closed.vertices, closed.faces)
    cap = 1 - np.cos(np.radians(40.0))
    shell = 2 * np.pi / 3 * (22.0 ** 3 - 20.0 ** 3) * cap
    assert volume == pytest.approx(shell, rel=0.03)  # the caps' ragged borders differ by a few %
    assert cartilage_area == pytest.approx(cartilage.to_trimesh().area) and bone_area == pytest.approx(bone.to_trimesh().area)
    assert np.bincount(closed.face_fields["part"]).tolist() == [
        cartilage.n_faces, bone.n_faces, len(boundary_loops(cartilage.faces)[0]) + len(boundary_loops(bone.faces)[0])]
    assert ctx.report["bone_flipped"] is True and ctx.report["genus"] == 0


def test_bone_wound_the_other_way_is_detected_and_kept(ctx):
    cartilage = grid_patch(n=8, size=4.0, z=1.0, label="cartilage")
    bone = grid_patch(n=6, size=4.0, z=0.0, label="bone")
    bone = bone.replace(vertices=bone.vertices, faces=bone.faces[:, ::-1])
    closed, _, _ = stitch(ctx, cartilage, bone)
    assert enclosed_volume(closed.vertices, closed.faces) == pytest.approx(16.0)
    assert any("face opposite ways" in w for w in ctx.warnings)


def test_both_surfaces_inverted_are_turned_outwards(ctx):
    cartilage = grid_patch(n=8, size=4.0, z=1.0, label="cartilage")
    bone = grid_patch(n=6, size=4.0, z=0.0, label="bone")
    flip = [m.replace(vertices=m.vertices, faces=m.faces[:, ::-1]) for m in (cartilage, bone)]
    closed, _, _ = stitch(ctx, *flip)
    assert enclosed_volume(closed.vertices, closed.faces) == pytest.approx(16.0)
    assert any("inward normals" in w for w in ctx.warnings)


@pytest.mark.parametrize("piece_size, warned", [(0.5, True), (0.05, False)])
def test_a_loose_piece_is_dropped_and_warned_about_above_a_tenth_of_a_percent(ctx, piece_size, warned):
    # 0.25 mm^2 beside a 16 mm^2 surface is 1.6 % of it: warned; 0.0025 mm^2 is a speck
    # below 0.1 %, counted in the report only. The areas exclude the piece either way.
    cartilage = grid_patch(n=8, size=4.0, z=1.0, label="cartilage")
    piece = grid_patch(n=1, size=piece_size, z=3.0)
    with_piece = Mesh.from_arrays(np.r_[cartilage.vertices, piece.vertices],
                                  np.r_[cartilage.faces, piece.faces + cartilage.n_vertices], label="cartilage")
    bone = grid_patch(n=6, size=4.0, z=0.0, label="bone")
    closed, cartilage_area, _ = stitch(ctx, with_piece, bone)
    assert cartilage_area == pytest.approx(16.0)
    assert ctx.report["cartilage_pieces_dropped"] == 1 and ctx.report["cartilage_faces_dropped"] == 2
    assert ctx.report["cartilage_area_dropped_mm2"] == pytest.approx(piece_size ** 2)
    assert any("2 borders" in w for w in ctx.warnings) == warned
    assert enclosed_volume(closed.vertices, closed.faces) == pytest.approx(16.0)


def test_triangle_hanging_on_one_border_vertex_is_dropped(ctx):
    cartilage = grid_patch(n=4, size=4.0, z=1.0, label="cartilage")
    corner = int(np.flatnonzero((cartilage.vertices[:, :2] == [4.0, 4.0]).all(axis=1))[0])
    hanging = np.r_[cartilage.vertices, [[5.0, 4.5, 1.0], [4.5, 5.0, 1.0]]]
    faces = np.r_[cartilage.faces, [[corner, cartilage.n_vertices, cartilage.n_vertices + 1]]]
    bone = grid_patch(n=5, size=4.0, z=0.0, label="bone")
    closed, cartilage_area, _ = stitch(ctx, Mesh.from_arrays(hanging, faces, label="cartilage"), bone)
    assert ctx.report["cartilage_pinch_faces_dropped"] == 1 and cartilage_area == pytest.approx(16.0)
    assert edge_report(closed.faces).is_closed_oriented_manifold


def test_hole_inside_the_border_is_refused(ctx):
    cartilage = grid_patch(n=6, size=6.0, z=1.0, label="cartilage")
    centre = cartilage.vertices[cartilage.faces].mean(axis=1)
    holed = cartilage.submesh(np.linalg.norm(centre[:, :2] - 3.0, axis=1) > 1.0)
    with pytest.raises(KernelError, match="hole"):
        stitch(ctx, holed, grid_patch(n=6, size=6.0, label="bone"))


def test_closed_input_is_refused(ctx, sphere):
    with pytest.raises(KernelError, match="closed"):
        stitch(ctx, sphere, grid_patch(label="bone"))


def test_perpendicular_surfaces_are_refused(ctx):
    wall = grid_patch(n=4, size=4.0, label="cartilage")
    wall = wall.replace(vertices=wall.vertices[:, [0, 2, 1]], faces=wall.faces)
    with pytest.raises(KernelError, match="degrees apart"):
        stitch(ctx, wall, grid_patch(n=4, size=4.0, label="bone"))


def test_pairs_of_parts_are_stitched_pair_by_pair_into_one_closed_piece_each(ctx):
    from cartpipe.kernels.volume import volume

    def pieces(specs, label):
        vertices, faces, pairs, offset = [], [], [], 0
        for x, z, size, pair in specs:
            patch = grid_patch(n=8, size=size, z=z)
            vertices.append(patch.vertices + [x, 0, 0])
            faces.append(patch.faces + offset)
            pairs.append(np.full(patch.n_faces, pair))
            offset += patch.n_vertices
        return Mesh.from_arrays(np.vstack(vertices), np.vstack(faces), label=label,
                                face_fields={"pair": np.concatenate(pairs)})

    # two slabs: 10 x 10 x 2 mm and 6 x 6 x 1 mm, the bone parts in the other order
    cartilage = pieces([(0.0, 2.0, 10.0, 0), (20.0, 1.0, 6.0, 1)], "cartilage")
    bone = pieces([(20.0, 0.0, 6.0, 1), (0.0, 0.0, 10.0, 0)], "bone")
    closed, cartilage_area, bone_area = stitch(ctx, cartilage, bone)
    assert edge_report(closed.faces).is_closed_oriented_manifold
    assert cartilage_area == pytest.approx(136.0) and bone_area == pytest.approx(136.0)
    assert [p["pair"] for p in ctx.report["pairs"]] == [0, 1]
    total = volume(ctx, closed)
    assert total == pytest.approx(236.0, rel=1e-12)
    table = ctx.report["parts"]
    assert [round(row["volume_mm3"], 9) for row in table] == [200.0, 36.0]
    assert [round(row["mean_thickness_mm"], 9) for row in table] == [2.0, 1.0]
    assert [row["cartilage_area_mm2"] for row in table] == pytest.approx([100.0, 36.0])


def test_a_pair_trimmed_away_on_one_side_is_named(ctx):
    cartilage = grid_patch(n=4, size=10.0, z=2.0, label="cartilage")
    bone = grid_patch(n=4, size=10.0, z=0.0, label="bone")
    cartilage = cartilage.with_fields(face={"pair": np.r_[np.zeros(16, int), np.ones(16, int)]})
    bone = bone.with_fields(face={"pair": np.zeros(32, int)})
    with pytest.raises(KernelError, match="pair 2 of 2: nothing is left of bone of pair 2 after trimming"):
        stitch(ctx, cartilage, bone)
