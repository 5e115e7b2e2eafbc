import numpy as np
import pytest

from cartpipe.context import KernelContext
from cartpipe.errors import KernelError
from cartpipe.kernels.drop_debris import drop_debris
from cartpipe.kernels.pair_parts import pair_parts
from cartpipe.values import Mesh
from tests.conftest import grid_patch


def ctx():
    return KernelContext(step="test", pipeline_dir=".", quiet=True)


def joined(*patches, label):
    vertices, faces, offset = [], [], 0
    for patch in patches:
        vertices.append(patch.vertices)
        faces.append(patch.faces + offset)
        offset += patch.n_vertices
    return Mesh.from_arrays(np.vstack(vertices), np.vstack(faces), label=label)


def plateau(x, z, size=20.0, n=20):
    patch = grid_patch(n=n, size=size, z=z)
    return Mesh.from_arrays(patch.vertices + [x, 0, 0], patch.faces)


def test_drop_debris_keeps_every_substantial_part_and_drops_specks():
    speck = plateau(100.0, 0.0, size=1.0, n=1)
    mesh = joined(plateau(0.0, 0.0), plateau(30.0, 0.0, size=16.0), speck, label="cartilage")
    context = ctx()
    kept = drop_debris(context, mesh, min_part_fraction=0.05)
    assert kept.n_faces == 2 * 400 * 2 and np.ptp(kept.vertices[:, 0]) == pytest.approx(46.0)
    assert context.report["pieces_dropped"] == 1 and context.report["area_dropped_mm2"] == pytest.approx(1.0)
    assert [p["area_mm2"] for p in context.report["parts_kept"]] == pytest.approx([400.0, 256.0])


def test_drop_debris_refuses_an_unmerged_export_and_names_repair():
    # Every triangle its own piece, touching the next through duplicate vertices: not debris.
    patch = plateau(0.0, 0.0, n=6)
    corners = patch.vertices[patch.faces].reshape(-1, 3)
    unmerged = Mesh.from_arrays(corners, np.arange(len(corners)).reshape(-1, 3), label="cartilage")
    with pytest.raises(KernelError, match="unmerged export") as error:
        drop_debris(ctx(), unmerged, min_part_fraction=0.05)
    assert "repair" in error.value.hint and "drop_debris" in error.value.hint


def test_two_plateaus_pair_with_the_bone_patch_under_each_whatever_the_order():
    cartilage = joined(plateau(0.0, 2.0), plateau(30.0, 2.0), label="cartilage")
    bone = joined(plateau(30.5, 0.0), plateau(-0.5, 0.0), label="bone")  # the other order
    context = ctx()
    paired_c, paired_b = pair_parts(context, cartilage, bone, min_overlap=0.5, one_to_one=True, unpaired="drop")
    assert paired_c.n_faces == cartilage.n_faces and paired_b.n_faces == bone.n_faces
    for pair in (0, 1):
        # every pair's cartilage lies over its own bone patch
        xc = paired_c.vertices[paired_c.vertex_fields["pair"] == pair, 0].mean()
        xb = paired_b.vertices[paired_b.vertex_fields["pair"] == pair, 0].mean()
        assert abs(xc - xb) < 1.0
    assert context.warnings == [] and len(context.report["pairs"]) == 2


def test_a_part_with_no_partner_is_named_not_blamed_on_registration():
    cartilage = joined(plateau(0.0, 2.0), plateau(60.0, 2.0), label="cartilage")
    bone = joined(plateau(0.0, 0.0), label="bone")
    context = ctx()
    paired_c, _ = pair_parts(context, cartilage, bone, min_overlap=0.5, one_to_one=True, unpaired="drop")
    assert paired_c.n_faces == cartilage.n_faces // 2
    assert len(context.warnings) == 1
    assert "cartilage part 2 of 2 (400 mm^2, centred at (70.0, 10.0, 2.0) mm) has no part of bone under it" \
        in context.warnings[0] and "registration" not in context.warnings[0]
    with pytest.raises(KernelError, match="cartilage part 2 of 2 .* has no part of bone under it"):
        pair_parts(ctx(), cartilage, bone, min_overlap=0.5, one_to_one=True, unpaired="error")


def test_surfaces_that_lie_over_nothing_stop_the_run():
    cartilage = joined(plateau(0.0, 2.0), plateau(30.0, 2.0), label="cartilage")
    bone = joined(plateau(200.0, 0.0), plateau(260.0, 0.0), label="bone")
    with pytest.raises(KernelError, match="no part of 'cartilage' lies over|no part of cartilage lies over"):
        pair_parts(ctx(), cartilage, bone, min_overlap=0.5, one_to_one=True, unpaired="drop")


def test_two_cartilage_parts_over_one_bone_share_it_unless_one_to_one():
    cartilage = joined(plateau(0.0, 2.0), plateau(30.0, 2.0, size=16.0), label="cartilage")
    bone = joined(plateau(-5.0, 0.0, size=60.0, n=60), label="bone")
    context = ctx()
    paired_c, paired_b = pair_parts(context, cartilage, bone, min_overlap=0.5, one_to_one=False, unpaired="drop")
    assert paired_c.n_faces == cartilage.n_faces and set(paired_c.vertex_fields["pair"]) == {0}
    context = ctx()
    paired_c, _ = pair_parts(context, cartilage, bone, min_overlap=0.5, one_to_one=True, unpaired="drop")
    assert paired_c.n_faces == 400 * 2
    assert "lies over bone part 1, which is paired with cartilage part 1" in context.warnings[0]


def test_a_closed_bone_does_not_lie_under_a_part_100_mm_away():
    # A closed bone has no border, so its nearest vertex was interior to it from anywhere: a second
    # cartilage part 100 mm away paired with it (overlap 1.0), and thickness blamed the 42 % trimmed on noise.
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    bone = Mesh.from_arrays(sphere.vertices, sphere.faces, label="bone")
    cap = sphere.faces[sphere.triangles_center[:, 2] > 5.0]
    near = Mesh.from_arrays(sphere.vertices * 1.2, cap)
    far = Mesh.from_arrays(sphere.vertices * 1.2 + [100.0, 0, 0], cap)
    cartilage = joined(near.submesh(np.ones(len(cap), bool)), far.submesh(np.ones(len(cap), bool)), label="cartilage")
    context = ctx()
    paired_c, _ = pair_parts(context, cartilage, bone, min_overlap=0.5, one_to_one=False, unpaired="drop")
    assert paired_c.n_faces == cartilage.n_faces // 2
    assert len(context.warnings) == 1 and "cartilage part" in context.warnings[0] and "max_gap_mm" in context.warnings[0]
    kept = paired_c.vertices.mean(axis=0)
    assert abs(kept[0]) < 1.0  # the part over the bone
