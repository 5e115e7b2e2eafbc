"""Tests of the stitch kernel (the algorithm's own tests: tests/geometry/test_stitching.py)."""

import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.values import Mesh
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.topology import edge_report
from cartpipe.kernels.stitch import stitch
from cartpipe.geometry.enclosed_volume import enclosed_volume
from tests.conftest import grid_patch
from tests.geometry.test_stitching import rotation, spherical_cap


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
    assert [p["pair"] for p in ctx.report["pairs"]] == [1, 2]  # reports number pairs from 1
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


def test_verify_asks_manifold3d_too_and_agrees(ctx):
    cartilage = spherical_cap(22.0, 40.0, 5, "cartilage", rotate=rotation(1))
    bone = spherical_cap(20.0, 40.0, 4, "bone", rotate=rotation(2))
    plain, area_1, area_2 = stitch(ctx, cartilage, bone)
    checked, check_1, check_2 = stitch(ctx, cartilage, bone, verify=True)
    assert np.array_equal(plain.faces, checked.faces) and (area_1, area_2) == (check_1, check_2)
    assert ctx.report["genus"] == 0


def test_the_default_proof_does_not_import_manifold3d():
    import subprocess
    import sys

    from tests.conftest import REPO

    # trimesh imports manifold3d when present: the patches are built from plain arrays here.
    script = ("import sys\n"
              "import numpy as np\n"
              "from cartpipe.context import KernelContext\n"
              "from cartpipe.kernels.stitch import stitch\n"
              "from cartpipe.values import Mesh\n"
              "g = np.arange(5.0)\n"
              "xy = np.stack(np.meshgrid(g, g, indexing='ij'), axis=-1).reshape(-1, 2)\n"
              "i, j = np.meshgrid(np.arange(4), np.arange(4), indexing='ij')\n"
              "k = (5 * i + j).ravel()\n"
              "faces = np.r_[np.c_[k, k + 5, k + 6], np.c_[k, k + 6, k + 1]]\n"
              "patch = lambda z, label: Mesh(np.c_[xy, np.full(len(xy), z)], faces, label=label)\n"
              "stitch(KernelContext(step='t', pipeline_dir='.', quiet=True), patch(1.0, 'cartilage'), patch(0.0, 'bone'))\n"
              "print('manifold3d' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, cwd=str(REPO))
    assert out.stdout.strip() == "False"


def test_the_closed_surface_carries_its_proof_to_volume(ctx):
    from cartpipe.kernels.volume import volume

    cartilage = spherical_cap(22.0, 40.0, 5, "cartilage", rotate=rotation(1))
    bone = spherical_cap(20.0, 40.0, 4, "bone", rotate=rotation(2))
    closed, _, _ = stitch(ctx, cartilage, bone)
    fresh = Mesh.from_arrays(closed.vertices, closed.faces)
    assert closed.edge_report.is_closed_oriented_manifold == edge_report(closed.faces).is_closed_oriented_manifold
    assert volume(ctx, closed) == pytest.approx(volume(ctx, fresh), rel=1e-12)


def test_verify_without_manifold3d_is_a_clear_refusal(ctx, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_manifold3d(name, *args, **kwargs):
        if name == "manifold3d":
            raise ImportError("No module named 'manifold3d'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_manifold3d)
    cartilage = grid_patch(n=6, size=4.0, z=1.0, label="cartilage")
    bone = grid_patch(n=5, size=4.0, z=0.0, label="bone")
    with pytest.raises(KernelError, match="needs manifold3d"):
        stitch(ctx, cartilage, bone, verify=True)
